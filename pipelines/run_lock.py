"""One process at a time on a run directory.

The lock is an `flock` on the run directory itself, so the operating system releases it when the
holder exits in any way (kill -9 included): there is never a stale lock to remove by hand. While it
is held, `<run>/.lock` says who holds it (pid, command, since when), for the refusal's message; it is
removed on release. A run directory the lock had to create is removed again if it is still empty, so
a command refused after taking the lock leaves no half-made run behind."""

from __future__ import annotations

import errno
import fcntl
import json
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

from ecoassist.errors import EcoAssistError
from ecoassist.io import write_json_atomic

HOLDER_FILE = ".lock"


class RunLockedError(EcoAssistError):
    """Another process holds the run directory."""


def _holder(run_dir: Path) -> str:
    try:
        h = json.loads((run_dir / HOLDER_FILE).read_text())
        return f"pid {h['pid']} ({h['command']}) since {h['since']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "another process (holder unknown)"


@contextmanager
def run_lock(run_dir: Path, command: str | None = None) -> Iterator[Path]:
    """Hold `run_dir` for this process; RunLockedError at once if another process holds it."""
    run_dir = Path(run_dir)
    created = not run_dir.exists()
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(run_dir, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError as exc:
        raise EcoAssistError(f"{run_dir}: cannot open the run directory ({exc.strerror})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise RunLockedError(f"{run_dir}: run directory in use by {_holder(run_dir)}; wait for it to finish "
                                 "or stop it (the lock goes with the process)") from None
        holder = run_dir / HOLDER_FILE
        try:
            try:
                write_json_atomic(holder, {"pid": os.getpid(), "since": datetime.now(UTC).isoformat(timespec="seconds"),
                                           "command": command or " ".join(["ecoassist", *sys.argv[1:]])})
            except OSError as exc:
                raise EcoAssistError(f"{run_dir}: cannot write in the run directory ({exc.strerror})") from None
            yield run_dir
        finally:
            holder.unlink(missing_ok=True)
            if created:
                try:
                    run_dir.rmdir()  # only if nothing was written
                except OSError:
                    pass
    finally:
        os.close(fd)  # releases the flock
