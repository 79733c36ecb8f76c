"""Atomic writes: all or none, no temp files or new directories left after a failure, and the error
names the artifact (and survives a process boundary)."""

from __future__ import annotations

import errno
import os
import pickle

import pytest

import ecoassist.io
from ecoassist.errors import EcoAssistError, OutputError
from ecoassist.io import check_writable, read_json_or_none, write_all_atomic, write_atomic, write_json_atomic


def test_a_failing_writer_leaves_the_previous_file_and_no_temp(tmp_path):
    target = tmp_path / "a.json"
    target.write_text("old")

    def fails(fh):
        fh.write(b"half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(OutputError, match=r"a\.json: cannot write: No space left on device"):
        write_atomic(target, fails)
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_an_error_of_the_writers_own_keeps_its_type(tmp_path):
    def reads_elsewhere(fh):
        (tmp_path / "absent").read_bytes()

    with pytest.raises(FileNotFoundError) as info:
        write_atomic(tmp_path / "a", reads_elsewhere)
    assert not isinstance(info.value, EcoAssistError) and list(tmp_path.iterdir()) == []


def test_write_all_is_all_or_none_and_removes_the_directories_it_made(tmp_path, monkeypatch):
    calls = []
    real_replace = os.replace

    class Os:
        def __getattr__(self, name):
            return getattr(os, name)

        def replace(self, a, b):
            calls.append(b)
            real_replace(a, b)

    monkeypatch.setattr(ecoassist.io, "os", Os())
    out = tmp_path / "new" / "dir"
    with pytest.raises(TypeError):
        write_all_atomic({out / "a.txt": "a", out / "b.txt": 3})  # type: ignore[dict-item]
    assert calls == [] and list(tmp_path.iterdir()) == []
    assert write_all_atomic({out / "a.txt": "a", out / "b.bin": b"b"}) == [out / "a.txt", out / "b.bin"]
    assert (out / "a.txt").read_text() == "a" and len(calls) == 2


def test_output_error_is_an_oserror_and_pickles():
    e = OutputError.of("/x/report.pdf", OSError(errno.EROFS, os.strerror(errno.EROFS)))
    back = pickle.loads(pickle.dumps(e))
    assert isinstance(back, OSError) and back.errno == errno.EROFS and str(back) == str(e)
    assert str(e).startswith("/x/report.pdf: cannot write: Read-only file system")


def test_check_writable_looks_at_the_nearest_existing_directory(tmp_path):
    check_writable(tmp_path / "not" / "yet")
    (tmp_path / "f").write_text("")
    check_writable(tmp_path / "f")  # an artifact to replace
    for path, directory in ((tmp_path / "f" / "sub", False), (tmp_path / "f", True)):
        with pytest.raises(OutputError, match="is not a directory"):
            check_writable(path, directory)


def test_an_optional_json_artifact_reads_as_none_when_missing_or_broken(tmp_path):
    assert read_json_or_none(tmp_path / "absent.json") is None
    (tmp_path / "broken.json").write_text("{not json")
    assert read_json_or_none(tmp_path / "broken.json") is None
    assert read_json_or_none(write_json_atomic(tmp_path / "good.json", {"a": [1, 2]})) == {"a": [1, 2]}
