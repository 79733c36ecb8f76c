"""Bad configs, parameter sets, drive cycles and output locations, each through the CLI: one line naming
the file (and key or line) and the problem, a non-zero exit, no traceback, nothing written."""

from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path

import pytest

import ecoassist.io
from ecoassist.models.parameters import PARAMS_DIR
from tests.bad_input.harness import expect_clean_refusal
from tests.reporting.fixtures import build_run


def _permissions_enforced() -> bool:
    """False where a read-only directory can be written anyway (root, or CAP_DAC_OVERRIDE)."""
    with tempfile.TemporaryDirectory() as d:
        os.chmod(d, 0o555)
        try:
            Path(d, "probe").touch()
        except PermissionError:
            return True
        finally:
            os.chmod(d, 0o755)
    return False


needs_permissions = pytest.mark.skipif(not _permissions_enforced(), reason="file permissions are not enforced "
                                       "for this user (root)")


def _train(tmp_path: Path, config: str | bytes, capsys, names: list[str]) -> str:
    """`train` with this config refuses it before writing anything (no run directory appears)."""
    cfg = tmp_path / "cfg.yaml"
    cfg.write_bytes(config if isinstance(config, bytes) else config.encode())
    argv = ["train", "--config", str(cfg), "--out", str(tmp_path / "run"), "--steps", "1"]
    return expect_clean_refusal(argv, capsys, names=["cfg.yaml", *names], watch=[tmp_path])


# -- the config file itself -------------------------------------------------------------------------------

@pytest.mark.parametrize("config, names", [
    pytest.param(b"name: x\ndescription: caf\xe9\n", ["line 2", "not UTF-8"], id="latin-1"),
    pytest.param(bytes(range(256)) * 4, ["binary"], id="binary"),
    pytest.param("training:\n  total_steps: [1, 2\n  seed: 3\n", ["line 3, column", "not valid YAML"], id="syntax"),
    pytest.param("training:\n\ttotal_steps: 5\n", ["line 2, column 1", "not valid YAML"], id="tab-indent"),
    pytest.param("reward:\n  w_a: 1\nreward:\n  w_f: 1\n", ["line 3", "'reward' given twice"], id="duplicate-key"),
    pytest.param("- plant\n- reward\n", ["mapping"], id="top-level-list"),
    pytest.param("training: 5\n", ["training:", "dictionary"], id="section-not-a-mapping"),
    pytest.param("campaign:\n  on: [artemis_urban]\n", ["line 2, column 3", "key 'on' is read as bool"],
                 id="boolean-key"),
])
def test_unreadable_config(tmp_path, capsys, config, names):
    _train(tmp_path, config, capsys, names)


@pytest.mark.parametrize("config, names", [
    pytest.param("training:\n  total_step: 5\n", ["training.total_step", "did you mean 'total_steps'"],
                 id="training-typo"),
    pytest.param("rewards:\n  w_a: 1\n", ["rewards: unknown key", "did you mean 'reward'"], id="section-typo"),
    pytest.param("agent:\n  batchsize: 64\n", ["agent.batchsize", "did you mean 'batch_size'"], id="agent-typo"),
    pytest.param("campaign:\n  drivers: [{name: distracted, gap_m: 20}]\n",
                 ["campaign.drivers[0].gap_m: unknown key"], id="list-item-typo"),
])
def test_unknown_key(tmp_path, capsys, config, names):
    _train(tmp_path, config, capsys, names)


@pytest.mark.parametrize("config, names", [
    pytest.param("agent:\n  batch_size: 1\n", ["agent.batch_size", "greater than or equal to 2", "got 1"], id="agent"),
    pytest.param("agent:\n  device: gpu\n", ["agent.device", "'cuda'"], id="agent-device"),
    pytest.param("agent:\n  batch_size: 8\n  retrace_steps: 15\n", ["agent:", "batch_size (8)"],
                 id="agent-cross-field"),
    pytest.param("training:\n  total_steps: lots\n", ["training.total_steps", "'lots'"], id="training"),
    pytest.param("training:\n  policy: {mode: fancy}\n", ["training.policy.mode", "'plain' or 'residual'"],
                 id="training-policy"),
    pytest.param("ecbf:\n  gains: [0.8]\n", ["ecbf.gains[1]", "missing"], id="ecbf"),
    pytest.param("campaign:\n  controllers: [magic]\n", ["campaign.controllers[0]", "'magic'"], id="campaign"),
    pytest.param("plant:\n  step_s: 0\n", ["plant.step_s", "greater than 0"], id="plant"),
    pytest.param("reward:\n  w_f: -1\n", ["reward.w_f", "greater than or equal to 0"], id="reward-negative"),
])
def test_bad_value_in_each_section(tmp_path, capsys, config, names):
    _train(tmp_path, config, capsys, names)


@pytest.mark.parametrize("value", [".inf", "-.inf", ".nan"])
def test_non_finite_reward_weight_refused_at_load(tmp_path, capsys, value):
    _train(tmp_path, f"reward:\n  w_a: {value}\n", capsys, ["reward.w_a", "finite"])


def test_non_finite_value_anywhere(tmp_path, capsys):
    _train(tmp_path, "agent:\n  max_grad_norm: .inf\n", capsys, ["agent.max_grad_norm", "finite"])


def test_non_finite_reward_weight_in_evaluate(tmp_path, capsys):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("reward:\n  w_T: .inf\n")
    run = tmp_path / "run"
    run.mkdir()
    expect_clean_refusal(["evaluate", "--run", str(run), "--config", str(cfg)], capsys,
                         names=["cfg.yaml", "reward.w_T", "finite"], watch=[tmp_path])


@pytest.mark.parametrize("config, names", [
    pytest.param("plant:\n  params: fast\n", ["plant.params", "unknown parameter set 'fast'", "paper"],
                 id="parameter-set"),
    pytest.param("training:\n  cycle: ftp76\n", ["training.cycle", "'ftp76'", "did you mean 'ftp75'"], id="cycle"),
    pytest.param("campaign:\n  cycles: [artemis_urban, wltc]\n", ["campaign.cycles[1]", "'wltc'"],
                 id="campaign-cycle"),
    pytest.param("campaign:\n  drivers: [{name: sleepy, initial_gap_m: 20}]\n", ["campaign.drivers[0].name",
                 "'conscientious'"], id="driver"),
    pytest.param("training:\n  randomization: {drivers: [sleepy]}\n", ["training.randomization.drivers[0]"],
                 id="randomized-driver"),
    pytest.param("campaign:\n  masses_kg: [7500, -5000]\n", ["campaign.masses_kg[1]", "-5000"], id="negative-mass"),
    pytest.param("training:\n  randomization: {mass_kg: [-5000, 10000]}\n",
                 ["training.randomization.mass_kg[0]", "-5000"], id="negative-randomized-mass"),
    pytest.param("campaign:\n  grades_rad: [5]\n", ["campaign.grades_rad[0]", "0.15"], id="grade-in-percent"),
])
def test_unknown_name_or_impossible_value(tmp_path, capsys, config, names):
    _train(tmp_path, config, capsys, names)


def _paper_with_a_negative_mass(tmp_path: Path) -> Path:
    """The paper parameter set, its mass (the default, so not in the file) given as -7500 kg."""
    params = tmp_path / "heavy.yaml"
    params.write_text((PARAMS_DIR / "paper.yaml").read_text().replace("\nvehicle:\n", "\nvehicle:\n  mass_kg: -7500\n"))
    return params


def test_parameter_file_named_by_the_config(tmp_path, capsys):
    params = _paper_with_a_negative_mass(tmp_path)
    _train(tmp_path, f"plant:\n  params: {params}\n", capsys, ["plant.params", "heavy.yaml", "vehicle.mass_kg",
                                                                "-7500"])


def test_unknown_parameter_set_on_the_command_line(tmp_path, capsys):
    expect_clean_refusal(["codegen-ecbf", "--params", "fast", "-o", str(tmp_path / "ecbf")], capsys,
                         names=["unknown parameter set 'fast'", "paper"], watch=[tmp_path])


@pytest.mark.parametrize("command", [["build-fmu"], ["codegen-ecbf", "-o", "OUT"]])
def test_negative_mass_in_a_parameter_file(tmp_path, capsys, command):
    params = _paper_with_a_negative_mass(tmp_path)
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in command] + ["--params", str(params)]
    expect_clean_refusal(argv, capsys, names=["heavy.yaml", "vehicle.mass_kg", "-7500"], watch=[tmp_path])


def test_unknown_config_name(tmp_path, capsys):
    expect_clean_refusal(["train", "--config", "papr", "--out", str(tmp_path / "run")], capsys,
                         names=["unknown config 'papr'", "paper"], watch=[tmp_path])


@pytest.mark.parametrize("config", ["/dev/zero", "{tmp}"], ids=["device", "directory"])
def test_config_that_is_not_a_file(tmp_path, capsys, config):
    path = config.format(tmp=tmp_path)
    expect_clean_refusal(["train", "--config", path, "--out", str(tmp_path / "run")], capsys,
                         names=[path, "not a regular file"], watch=[tmp_path])


def test_campaign_file_not_utf8(tmp_path, capsys):
    run, campaign = tmp_path / "run", tmp_path / "campaign.yaml"
    run.mkdir()
    campaign.write_bytes(b"cycles: [artemis_urban]\n# \xff\n")
    expect_clean_refusal(["evaluate", "--run", str(run), "--campaign", str(campaign)], capsys,
                         names=["campaign.yaml", "line 2", "UTF-8"], watch=[tmp_path])


# -- drive cycles ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("text, names", [
    pytest.param("time_s,speed_kmh\n0,0\n1,abc\n", ["line 3, column 2", "'abc' is not a number"], id="text-cell"),
    pytest.param("time_s,speed_kmh,grade\n0,0,0\n1,,0\n", ["line 3, column 2", "'' is not a number"], id="empty-cell"),
    pytest.param("time_s,speed_kmh\n0,0\n1,nan\n", ["line 3, column 2", "not a finite number"], id="nan"),
    pytest.param("time_s,speed_kmh\n0,0\ninf,3\n", ["line 3, column 1", "not a finite number"], id="inf-time"),
    pytest.param("time_s,speed_kmh\n0,0\n2,1\n1,2\n", ["line 4", "before the previous row's 2 s"], id="time-back"),
    pytest.param("time_s,speed_kmh\n0,0\n1,1\n1,2\n", ["line 4", "repeats the previous row's"], id="time-duplicate"),
    pytest.param("time_s,speed_kmh\n0,0\n1,-5\n", ["line 3", "speed -5 km/h"], id="negative-speed"),
    pytest.param("time_s,speed_mps\n0,0\n1,500\n", ["line 3", "speed 500 m/s"], id="too-fast"),
    pytest.param("time_s,speed_mps\n0,0\n", ["1 data row(s)"], id="one-row"),
    pytest.param("time_s,speed_mps\n", ["0 data row(s)"], id="header-only"),
    pytest.param("time_s,speed_mps\n0\n1\n", ["line 2", "expected time and speed"], id="one-column"),
    pytest.param("time_s,speed_mps,grade\n0,0,0\n1,1\n", ["line 3", "2 columns", "has 3"], id="ragged"),
    pytest.param("time,velocity\n0,0\n1,3\n", ["cannot tell the speed unit"], id="no-unit"),
    pytest.param("time_s,speed_furlongs\n0,0\n1,3\n", ["cannot tell the speed unit"], id="unknown-unit"),
    pytest.param("time_s,speed (km/h or mph)\n0,0\n1,3\n", ["several speed units"], id="ambiguous-unit"),
    pytest.param(b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR", ["binary"], id="binary"),
    pytest.param(b"time_s,speed_kmh\n0,0\n1,\xb05\n", ["line 3", "not UTF-8"], id="latin-1"),
])
def test_malformed_cycle(tmp_path, capsys, text, names):
    cycle = tmp_path / "lead.csv"
    cycle.write_bytes(text if isinstance(text, bytes) else text.encode())
    _train(tmp_path, f"training:\n  cycle: {cycle}\n", capsys, ["training.cycle", "lead.csv", *names])


def test_missing_cycle_file(tmp_path, capsys):
    _train(tmp_path, f"campaign:\n  cycles: [{tmp_path / 'nope.csv'}]\n", capsys,
           ["campaign.cycles[0]", "nope.csv", "not found"])


# -- output locations -------------------------------------------------------------------------------------

def _read_only_dir(tmp_path: Path) -> Path:
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    return d


@needs_permissions
@pytest.mark.parametrize("command", [
    pytest.param(["build-fmu", "-o", "{ro}/truck.fmu"], id="build-fmu"),
    pytest.param(["codegen-ecbf", "-o", "{ro}/ecbf"], id="codegen-ecbf"),
    pytest.param(["report", "--run", "{run}", "--out", "{ro}/report"], id="report"),
    pytest.param(["identify", "--fmu", "fmu/build/truck_paper.fmu", "-o", "{ro}/spec.yaml"], id="identify"),
])
def test_read_only_output_directory(tmp_path, capsys, command):
    run = tmp_path / "run"
    run.mkdir()
    ro = _read_only_dir(tmp_path)
    argv = [a.format(ro=ro, run=run) for a in command]
    try:
        expect_clean_refusal(argv, capsys, names=[str(ro), "cannot write", "Permission denied"], watch=[tmp_path])
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("command", [
    pytest.param(["codegen-ecbf", "-o", "{file}/ecbf"], id="codegen-ecbf"),
    pytest.param(["report", "--run", "{run}", "--out", "{file}"], id="report"),
    pytest.param(["identify", "--fmu", "fmu/build/truck_paper.fmu", "-o", "{file}/spec.yaml"], id="identify"),
])
def test_output_directory_is_a_file(tmp_path, capsys, command):
    run, file = tmp_path / "run", tmp_path / "notes.txt"
    run.mkdir()
    file.write_text("mine\n")
    argv = [a.format(file=file, run=run) for a in command]
    expect_clean_refusal(argv, capsys, names=["notes.txt", "cannot write", "not a directory"], watch=[tmp_path])


def test_run_directory_under_a_file(tmp_path, capsys):
    """An OSError that no writer turned into a line (here: making the run directory) is one line naming
    the path, from the command line's last resort."""
    (tmp_path / "notes.txt").write_text("mine\n")
    expect_clean_refusal(["train", "--out", str(tmp_path / "notes.txt" / "run"), "--steps", "1"], capsys,
                         names=["notes.txt", "Not a directory"], watch=[tmp_path])


class _FullDisk:
    """ecoassist.io's `os`, except that writes into the temp files of the artifacts named `full` fail
    as on a full disk (ENOSPC, no filename), as a real full file system fails them."""

    def __init__(self, full: str) -> None:
        self.full = full

    def __getattr__(self, name):
        return getattr(os, name)

    def fdopen(self, fd, mode):
        fh = os.fdopen(fd, mode)
        if self.full not in os.readlink(f"/proc/self/fd/{fd}"):
            return fh

        class Full:
            def __enter__(self):
                return self

            def __exit__(self, *exc):
                fh.close()

            def write(self, data):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        return Full()


@pytest.mark.parametrize("command, out, files, full", [
    pytest.param(["codegen-ecbf", "-o", "{out}"], "ecbf", ["ecbf.h", "ecbf.c", "ecbf_test.c", "README.md"],
                 "ecbf_test.c", id="codegen-ecbf"),
    pytest.param(["report", "--run", "{run}", "--out", "{out}"], "report", ["report.html", "report.pdf", "junit.xml"],
                 "junit.xml", id="report"),
])
def test_full_disk_leaves_the_previous_artifacts(tmp_path, capsys, monkeypatch, command, out, files, full):
    """The last file of the set hits a full disk: the previous set stays whole (none of it replaced)."""
    run = build_run(tmp_path, train=False, evaluate=False)
    out_dir = tmp_path / out
    out_dir.mkdir()
    for name in files:
        (out_dir / name).write_text(f"previous {name}\n")
    monkeypatch.setattr(ecoassist.io, "os", _FullDisk(full))
    argv = [a.format(out=out_dir, run=run) for a in command]
    expect_clean_refusal(argv, capsys, names=[full, "cannot write", "No space left on device"], watch=[tmp_path])
