"""Worker processes that leave nothing behind: forked children (on Linux) that die with their parent
(kill -9 included) and keep their temporary files in a private directory removed on every way out.
Used by the evaluation pool and by parallel training seeds."""

from __future__ import annotations

import ctypes
import multiprocessing
import multiprocessing.util
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable

# Forked on Linux: the workers are then the parent's own children, which PR_SET_PDEATHSIG relies on.
CTX = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else None)


def die_with_parent(parent_pid: int) -> None:
    """SIGTERM to this worker when the parent dies (kill -9 included), so no worker outlives it."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    else:  # pragma: no cover - no prctl: watch the parent instead
        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(0.5)
            os.kill(os.getpid(), signal.SIGTERM)

        threading.Thread(target=watch, daemon=True).start()
    if os.getppid() != parent_pid:  # it died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


def init_worker_process(parent_pid: int, tmp_root: str, close: Callable[[], None] | None = None) -> None:
    """A worker's set-up: its own temp directory (an FMU's extraction lands there) removed on every
    way out (normal exit, SIGTERM from the pool or from the parent's death), after `close`."""
    tmp = tempfile.mkdtemp(prefix=f"worker{os.getpid()}-", dir=tmp_root)
    tempfile.tempdir = tmp

    def cleanup() -> None:
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            os.rmdir(tmp_root)  # the last worker out removes the pool's directory (the parent may be gone)
        except OSError:
            pass

    def on_term(signum: int, _frame) -> None:
        cleanup()
        os._exit(128 + signum)

    def at_exit() -> None:
        if close is not None:
            close()
        cleanup()

    signal.signal(signal.SIGTERM, on_term)
    die_with_parent(parent_pid)
    multiprocessing.util.Finalize(None, at_exit, exitpriority=0)  # run at a worker's normal exit
