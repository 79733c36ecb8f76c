"""The evaluation log `<run>/eval/episodes.jsonl`: one JSON line per episode key.

Lines are appended as episodes finish, so an interruption loses at most the line being written (a
torn last line, which readers skip). Before a campaign runs, the log is rewritten atomically without
the records it is about to redo (failed ones, stale ones) and without torn lines, so that the file
holds exactly one current record per key at every moment."""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import TextIO

from ecoassist.io import write_text_atomic


def read_log(path: Path) -> tuple[dict[str, dict], int]:
    """The records by key (the last line of a key wins) and the number of unparsable lines."""
    if not path.exists():
        return {}, 0
    records: dict[str, dict] = {}
    torn = 0
    for line in path.read_text(errors="replace").splitlines():
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            records[rec["key"]] = rec
        except (json.JSONDecodeError, KeyError, TypeError):
            torn += 1  # a line torn by an interruption or a full disk: its episode is simply redone
    return records, torn


def needs_rewrite(path: Path, torn: int) -> bool:
    """Whether appending to the log as it is would go wrong: torn lines, or a last line without its
    newline (the next record would be glued onto it)."""
    if torn:
        return True
    if not path.exists() or path.stat().st_size == 0:
        return False
    with path.open("rb") as fh:
        fh.seek(-1, 2)
        return fh.read(1) != b"\n"


def rewrite_log(path: Path, records: Iterable[dict]) -> None:
    """Replace the log by these records, atomically (a failure leaves the old log as it was)."""
    write_text_atomic(path, "".join(json.dumps(r) + "\n" for r in records))


def append_record(log: TextIO, rec: dict) -> None:
    """One whole line per episode, flushed as it finishes."""
    log.write(json.dumps(rec) + "\n")
    log.flush()
