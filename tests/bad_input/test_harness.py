"""The suite's own check: it catches what it is meant to catch."""

from __future__ import annotations

import pytest

from tests.bad_input.harness import _diff, check_refusal, snapshot


def test_a_traceback_two_lines_rc0_or_a_missing_name_fail_the_check():
    good = "ecoassist train: error: cfg.yaml: agent.batch_size: must be >= 2"
    assert check_refusal(2, "", good + "\n", ["cfg.yaml", "batch_size"], 2) == good
    for rc, err, names in [(0, good, []), (2, "Traceback (most recent call last):\n" + good, []),
                           (2, good + "\nmore", []), (2, good, ["other.yaml"]), (2, "cfg.yaml: bad", [])]:
        with pytest.raises(AssertionError):
            check_refusal(rc, "", err, names, None)


def test_snapshot_sees_new_changed_and_removed_files(tmp_path):
    (tmp_path / "a").write_text("1")
    (tmp_path / "b").write_text("2")
    before = snapshot([tmp_path])
    (tmp_path / "a").write_text("3")
    (tmp_path / "b").unlink()
    (tmp_path / "c").write_text("4")
    assert sorted(x[0] for x in _diff(before, snapshot([tmp_path]))) == ["+", "-", "~"]
