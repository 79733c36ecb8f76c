"""Reading and writing artifacts. Writes are atomic: a temp file beside the target, then a rename, so
that a crash, a full disk or a bad input never leaves a half-written artifact in place of a good one.
A write that fails for the file system's reasons (read-only, full, no permission) raises OutputError
naming the artifact; artifacts that belong together are written all or none (`write_all_atomic`)."""

from __future__ import annotations

import errno
import json
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, BinaryIO

from ecoassist.errors import OutputError

_UMASK = os.umask(0)
os.umask(_UMASK)

Writer = Callable[[BinaryIO], None]


def write_atomic(path: Path, writer: Writer) -> Path:
    path = Path(path)
    _commit(_write_temps({path: writer}))
    return path


def remove_stale_temps(path: Path) -> None:
    """Remove the temp files that writes of `path` left behind when their process was killed (no other
    writer may be running: the caller holds the run's lock)."""
    path = Path(path)
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        tmp.unlink(missing_ok=True)


def write_all_atomic(files: Mapping[Path, bytes | str]) -> list[Path]:
    """Several artifacts that belong together (a report's HTML, PDF and JUnit; a code package): all are
    written to temp files first and renamed into place only when every one is written, so a failure
    leaves the previous set as it was, not a mix of old and new."""
    data = {Path(p): (d.encode("utf-8") if isinstance(d, str) else d) for p, d in files.items()}
    pairs = _write_temps({p: (lambda fh, d=d: fh.write(d)) for p, d in data.items()})
    _commit(pairs)
    return list(data)


def write_bytes_atomic(path: Path, data: bytes) -> Path:
    return write_atomic(path, lambda fh: fh.write(data))


def write_text_atomic(path: Path, text: str) -> Path:
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: Path, obj: Any) -> Path:
    return write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False, default=json_default) + "\n")


def read_json_or_none(path: Path) -> Any:
    """An artifact's JSON, or None when it is missing or unreadable (an optional record, or a cache that
    is recomputed)."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def copy_atomic(src: Path, dst: Path) -> None:
    """Copy a file, or a directory's files (merged into `dst`), each written atomically."""
    src, dst = Path(src), Path(dst)
    files = sorted(p for p in src.rglob("*") if p.is_file()) if src.is_dir() else [src]
    for f in files:
        write_bytes_atomic(dst / f.relative_to(src) if src.is_dir() else dst, f.read_bytes())


def check_writable(path: Path, directory: bool = False) -> None:
    """Refuse an output location (an artifact's path, or with `directory` the directory for several)
    that cannot be written before long work is spent on its contents: its nearest existing directory
    must be writable. (A full disk shows only when writing; that is an OutputError too.)"""
    target = Path(path)
    p = target.absolute()
    if p.is_file() and not directory:
        p = p.parent  # an artifact that exists is replaced within its directory
    while not p.exists() and p != p.parent:
        p = p.parent
    if not p.is_dir():
        raise OutputError.of(target, OSError(errno.ENOTDIR, f"{p} is not a directory"))
    if not os.access(p, os.W_OK | os.X_OK):
        code = errno.EROFS if os.statvfs(p).f_flag & os.ST_RDONLY else errno.EACCES
        raise OutputError.of(target, OSError(code, os.strerror(code)))


def _write_temps(writers: Mapping[Path, Writer]) -> list[tuple[Path, Path]]:
    """(temp, target) per file, each temp beside its target (same file system: the rename is atomic).
    On any failure the temps and the directories made for them are removed."""
    pairs: list[tuple[Path, Path]] = []
    made: list[Path] = []
    try:
        for path, writer in writers.items():
            try:
                made += _make_parents(path.parent)
                fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            except OSError as exc:
                raise OutputError.of(path, exc) from None
            pairs.append((Path(tmp), path))
            try:
                with os.fdopen(fd, "wb") as fh:
                    writer(fh)
                os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; artifacts are for colleagues to read
            except OSError as exc:
                # the file system's refusal (no filename: a write to the temp); an error of the writer's
                # own, e.g. reading another file, keeps its type and its filename
                if exc.filename in (None, tmp) and not isinstance(exc, OutputError):
                    raise OutputError.of(path, exc) from None
                raise
    except BaseException:
        for tmp, _ in pairs:
            tmp.unlink(missing_ok=True)
        for d in reversed(made):
            try:
                d.rmdir()
            except OSError:
                pass
        raise
    return pairs


def _make_parents(directory: Path) -> list[Path]:
    """mkdir -p; the directories it made, outermost first."""
    missing = []
    p = directory
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    directory.mkdir(parents=True, exist_ok=True)
    return missing[::-1]


def _commit(pairs: list[tuple[Path, Path]]) -> None:
    for k, (tmp, path) in enumerate(pairs):
        try:
            os.replace(tmp, path)
        except OSError as exc:
            for t, _ in pairs[k:]:
                t.unlink(missing_ok=True)
            raise OutputError.of(path, exc) from None


def json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.integer | np.floating | np.bool_):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")
