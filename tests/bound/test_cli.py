"""`ecoassist bound` end to end on a short cycle: result, figure, cache; and a bad input's one-line error."""

import json

from ecoassist.models.parameters import DATA_DIR
from ecoassist.pipelines.cli import main


def test_bound_command_writes_result_and_figure_and_reuses_the_cache(tmp_path, truck_fmu, capsys):
    lines = (DATA_DIR / "cycles" / "artemis_urban_kmh.csv").read_text().splitlines()
    cycle = tmp_path / "artemis_60s_kmh.csv"
    cycle.write_text("\n".join(lines[:62]) + "\n")
    out = tmp_path / "b" / "bound.json"
    args = ["bound", "--cycle", str(cycle), "--no-resim", "--lambdas", "0.3", "3", "1000", "--cache",
            str(tmp_path / "cache"), "-o", str(out)]
    assert main(args) == 0
    res = json.loads(out.read_text())
    assert out.with_suffix(".png").read_bytes().startswith(b"\x89PNG")
    assert res["at_target"]["a_rms"] <= res["target_a_rms"] and len(res["front"]) >= 3
    cached = sorted(p.name for p in (tmp_path / "cache" / res["key"]).iterdir())
    assert main(args) == 0  # the same inputs: every point from the cache, none solved again
    assert sorted(p.name for p in (tmp_path / "cache" / res["key"]).iterdir()) == cached
    assert json.loads(out.read_text())["front"] == res["front"]
    assert "Tier A at a_rms" in capsys.readouterr().out


def test_bound_command_bad_driver_is_one_line(tmp_path, capsys):
    assert main(["bound", "--driver", "sleepy", "--cache", str(tmp_path), "-o", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sleepy" in err[0]
    assert not (tmp_path / "x.json").exists()


def test_the_cache_key_reads_what_the_code_does(tmp_path, monkeypatch):
    """The code's part of the cache key ignores docstrings, comments and layout, and changes with the code."""
    from ecoassist.pipelines import bound_episode as bound

    monkeypatch.setattr(bound, "REPO", tmp_path)
    src = 'def f(x):\n    """Twice x."""\n    return 2 * x  # doubled\n'
    (tmp_path / "m.py").write_text(src)
    before = bound.code_digest(("m.py",))
    changed = '"""A module."""\n\ndef f(x):\n    """Two times x."""\n    return (2 *\n            x)\n'
    (tmp_path / "m.py").write_text(changed)
    assert bound.code_digest(("m.py",)) == before
    (tmp_path / "m.py").write_text(src.replace("2 * x", "3 * x"))
    assert bound.code_digest(("m.py",)) != before
