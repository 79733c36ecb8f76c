"""`python -m ecoassist.pipelines.lag_figures`: identify a variant, three baseline_ecbf rows (former margin,
new margin lag-free, lag-aware), written into a README between its markers; a README without them is refused."""

from __future__ import annotations

from ecoassist.pipelines.lag_figures import main


def test_box_demo_figures_land_between_the_markers(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- lag_figures:box_demo:begin -->\nold\n<!-- lag_figures:box_demo:end -->\nafter\n")
    out = tmp_path / "run"
    assert main(["--variant", "box_demo", "--scenarios", "2", "--workers", "1", "--out", str(out),
                 "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert "old" not in text and text.startswith("intro\n") and text.endswith("after\n")
    lines = (out / "figures.txt").read_text().splitlines()
    assert lines[0].startswith("box_demo: identified torque lag 0.4") and "cycles artemis_urban, nycc;" in lines[1]
    rows = [x for x in lines if x.startswith("baseline_ecbf")]
    assert len(rows) == 3 and all("2/2 episodes" in x for x in rows)
    assert "relative degree 2" in rows[0] and "relative degree 2" in rows[1] and "relative degree 3" in rows[2]
    assert all(x in text for x in lines)
    bare = tmp_path / "bare.md"
    bare.write_text("no markers\n")
    assert main(["--variant", "box_demo", "--scenarios", "2", "--out", str(out), "--readme", str(bare)]) == 1
    assert "no '<!-- lag_figures:box_demo:begin -->'" in capsys.readouterr().err and bare.read_text() == "no markers\n"
