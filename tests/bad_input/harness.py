"""The bad-input suite's one assertion: for a bad input, `ecoassist` exits non-zero with one line that
names the file (and key or signal) and the problem, no traceback, and leaves the watched directories
exactly as they were (no new, changed or removed file).

    def test_x(tmp_path, capsys):
        expect_clean_refusal(["evaluate", "--run", str(run)], capsys, names=["campaign.yaml", "cycles"],
                             watch=[run])

In-process (`pipelines.cli.main`): an exception that escapes `main` fails the test with its traceback,
which is what the suite is for. `run_cli_subprocess` runs the real console entry point where the
process itself matters (exit status of a crash, signals, a second process).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

from ecoassist.pipelines.cli import main

REPO = Path(__file__).resolve().parents[2]


def snapshot(roots: Iterable[Path]) -> dict[str, tuple[int, str]]:
    """Every file under the roots: (size, sha256). Directories that do not exist count as empty."""
    files: dict[str, tuple[int, str]] = {}
    for root in roots:
        root = Path(root)
        if not root.exists():
            continue
        for p in sorted(root.rglob("*")):
            if p.is_file():
                data = p.read_bytes()
                files[str(p)] = (len(data), hashlib.sha256(data).hexdigest())
            elif p.is_dir():
                files[str(p) + "/"] = (0, "")
    return files


def _diff(before: dict, after: dict) -> list[str]:
    added = sorted(set(after) - set(before))
    removed = sorted(set(before) - set(after))
    changed = sorted(k for k in set(before) & set(after) if before[k] != after[k])
    return [f"+ {k}" for k in added] + [f"- {k}" for k in removed] + [f"~ {k}" for k in changed]


def check_refusal(rc: int, stdout: str, stderr: str, names: Sequence[str], expect_rc: int | None) -> str:
    """The error line, after checking the refusal's form (raises AssertionError otherwise)."""
    assert "Traceback" not in stderr and "Traceback" not in stdout, stderr
    assert rc != 0, f"exit code 0 for a bad input; stdout:\n{stdout}\nstderr:\n{stderr}"
    if expect_rc is not None:
        assert rc == expect_rc, f"exit code {rc}, expected {expect_rc}; stderr:\n{stderr}"
    lines = [ln for ln in stderr.splitlines() if ln.strip() and not ln.lstrip().startswith(("warn", "Warn"))]
    assert len(lines) == 1, f"expected one error line, got {len(lines)}:\n{stderr}"
    line = lines[0]
    assert ": error: " in line, line
    for name in names:
        assert name in line, f"the error does not name {name!r}: {line}"
    return line


def expect_clean_refusal(argv: Sequence[str], capsys, names: Sequence[str] = (), watch: Iterable[Path] = (),
                         expect_rc: int | None = 2) -> str:
    """Run `ecoassist argv` in-process and check the refusal; returns the error line."""
    watch = list(watch)
    before = snapshot(watch)
    capsys.readouterr()
    rc = main(list(argv))
    out, err = capsys.readouterr()
    line = check_refusal(rc, out, err, names, expect_rc)
    changes = _diff(before, snapshot(watch))
    assert not changes, "the refusal changed the watched directories:\n" + "\n".join(changes)
    return line


def run_cli_subprocess(argv: Sequence[str], cwd: Path | None = None, timeout: float = 600,
                       env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """`python -m ecoassist.pipelines argv` as its own process, with this checkout first on the path."""
    full_env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
                **(env or {})}
    return subprocess.run([sys.executable, "-m", "ecoassist.pipelines", *argv], cwd=cwd or REPO, capture_output=True,
                          text=True, timeout=timeout, env=full_env)
