"""gcc for the generated C: the shared library the loop calls, compiled once and cached by the sha256
of the sources and the flags under fmu/build/ecbf/<hash>/, and the package's harness, compiled with
its documented command and run."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ecoassist.io import write_text_atomic
from ecoassist.safety.derivation import SafetyError

BUILD_DIR = Path(__file__).resolve().parents[3] / "fmu" / "build" / "ecbf"
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")
HARNESS_ARGS = (*CFLAGS, "ecbf.c", "ecbf_test.c", "-o", "ecbf_test", "-lm")
HARNESS_COMMAND = " ".join(("gcc", *HARNESS_ARGS))  # as the package's README and harness print it


@dataclass(frozen=True)
class EcbfSources:
    """ecbf.c and ecbf.h of one design; their sha256 (with the flags) names the build and the code."""

    c: str
    h: str

    @property
    def sha256(self) -> str:
        return hashlib.sha256((self.c + "\0" + self.h + "\0" + " ".join(CFLAGS)).encode()).hexdigest()


def _gcc() -> str:
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        raise SafetyError("no C compiler (gcc or cc on PATH) for the ECBF filter; use backend='casadi'")
    return gcc


def compiled_library(src: EcbfSources, build_dir: Path | None = None) -> Path:
    """libecbf.so for these sources, compiled once and cached under build_dir/<sha256[:16]>/."""
    d = Path(build_dir or BUILD_DIR) / src.sha256[:16]
    lib = d / "libecbf.so"
    if lib.exists():
        return lib
    d.mkdir(parents=True, exist_ok=True)
    write_text_atomic(d / "ecbf.h", src.h)
    write_text_atomic(d / "ecbf.c", src.c)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".libecbf.", suffix=".so")
    os.close(fd)
    try:
        cmd = [_gcc(), *CFLAGS, "-fPIC", "-shared", str(d / "ecbf.c"), "-o", tmp, "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SafetyError(f"{d / 'ecbf.c'}: gcc failed ({proc.returncode}):\n{proc.stderr.strip()}")
        os.replace(tmp, lib)  # atomic: concurrent builders of the same sources agree on the result
    finally:
        Path(tmp).unlink(missing_ok=True)
    return lib


def run_harness(package_dir: Path, reps: int | None = None) -> subprocess.CompletedProcess:
    """Compile the harness with the documented command (in a temp dir) and run it."""
    gcc = _gcc()
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("ecbf.c", "ecbf.h", "ecbf_test.c"):
            shutil.copy(Path(package_dir) / name, tmp)
        build = subprocess.run([gcc, *HARNESS_ARGS], cwd=tmp, capture_output=True, text=True)
        if build.returncode != 0:
            raise SafetyError(f"{package_dir}: the harness does not compile:\n{build.stderr.strip()}")
        args = [str(Path(tmp) / "ecbf_test")] + ([str(reps)] if reps else [])
        return subprocess.run(args, cwd=tmp, capture_output=True, text=True)
