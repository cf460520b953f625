"""Bad input never crashes, hangs or writes invalid output: one line naming the key, exit 2.

Each test states the property; the fuzz test (hypothesis, seeded) over every registered
scenario is in tests/test_fuzz_overrides.py.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from primo.diagrams.cli import main
from primo.diagrams.config import load_config
from primo.diagrams.joint_motion.schema import JointMotionScenario
from primo.diagrams.registry import load_scenario, scenario_names
from primo.diagrams.simulate import json_safe, write_json
from primo.diagrams.validation import ValidateScenario
from primo.systems.core.errors import ConfigError


def strict_json(path):
    """Parses a JSON file as any strict reader would (NaN / Infinity are errors)."""

    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    return json.loads(path.read_text(), parse_constant=refuse)


def run_cli(capsys, *argv):
    """(exit code, stdout, stderr) of the primo CLI run in-process."""
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(err: str, *words: str) -> None:
    """Stderr is one 'primo: error:' line containing each word (no traceback)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("primo: error: "), err
    for word in words:
        assert word in lines[0], (word, lines[0])


# ------------------------------------------------------------------------ short durations


@pytest.mark.parametrize("name", scenario_names())
def test_any_duration_gives_metrics_figures_and_strict_json(name, tmp_path, capsys):
    """A 0.01 s run of every scenario writes strict-JSON metrics, figures and the recording.

    Metrics whose window the run did not reach are null, with the reason under "missing".
    """
    code, out, err = run_cli(
        capsys, "simulate", name, "--duration", "0.01", "--out", str(tmp_path), "--no-progress"
    )
    assert code == 0, err
    metrics = strict_json(tmp_path / "metrics.json")
    for key, reason in metrics.get("missing", {}).items():
        assert metrics.get(key.split(".")[0]) is None or "[" in key, key
        assert "the run ended at t = 0.01 s" in reason or "not finite" in reason, reason
    assert metrics["files"]["figures"] and all(
        (tmp_path / p.split("/")[-1]).exists() for p in metrics["files"]["figures"]
    )
    assert (tmp_path / "recording.rrd").exists()


def test_a_window_the_run_did_not_reach_is_missing_with_its_reason(tmp_path, capsys):
    """hand_cylinder_mass_change for 0.5 s: the post-change metrics are null, reasons given."""
    code, out, err = run_cli(
        capsys,
        "simulate",
        "hand_cylinder_mass_change",
        "--duration",
        "0.5",
        "--out",
        str(tmp_path),
        "--no-progress",
    )
    assert code == 0, err
    metrics = strict_json(tmp_path / "metrics.json")
    assert metrics["z_drop_after_mass_change"] is None
    assert metrics["missing"]["z_drop_after_mass_change"] == (
        "needs samples after mass_change.time = 1 s (the run ended at t = 0.5 s)"
    )
    assert "z_drop_after_mass_change: missing, needs samples after" in out


def test_json_safe_replaces_non_finite_numbers_and_says_why(tmp_path):
    """NaN/±inf anywhere become null and are listed under "missing"; the file is strict JSON."""
    data = {"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": -np.inf}, "e": np.float64(2)}
    reasons = {}
    assert json_safe(data, reasons) == {"a": None, "b": [1.0, None], "c": {"d": None}, "e": 2.0}
    assert reasons == {
        "a": "not finite (nan)",
        "b[1]": "not finite (inf)",
        "c.d": "not finite (-inf)",
    }
    write_json(tmp_path / "m.json", data)
    assert strict_json(tmp_path / "m.json")["missing"]["b[1]"] == "not finite (inf)"


# ------------------------------------------------------------------------ refused values


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--duration", "inf"], ["duration", "finite"]),
        (["--duration", "nan"], ["duration", "finite"]),
        (["--duration", "-1"], ["duration", "> 0"]),
        (["--duration", "0"], ["duration", "> 0"]),
        (["--set", "duration=-1"], ["duration", "> 0"]),
        (["--set", "duration=.inf"], ["duration", "finite"]),
        (["--set", "duration=abc"], ["'duration'", "expects a float", "'abc'"]),
        (["--set", "controller.kp=[-400.0]"], ["controller.kp[0]", "--allow-unstable"]),
        (["--set", "controller.kd=[-200.0]"], ["controller.kd[0]", "--allow-unstable"]),
        (["--set", "controller.kp=[1.0, .nan]"], ["controller.kp[1]", "finite"]),
        (["--set", "logger.signal_period=0"], ["logger.signal_period", "> 0"]),
        (["--set", "motion.max_jerk=[1, 2]"], ["motion.max_jerk", "expects a float"]),
        (["--set", "initial_q=[3, 3, 3, 3, 3, 3, 3]"], ["initial_q", "joint limits"]),
        (["--set", "model=3"], ["'model'", "expects a str", "quote it"]),
    ],
)
def test_bad_values_are_one_line_errors_naming_the_key(argv, words, tmp_path, capsys):
    """Refused before anything is built: exit 2, one line naming the key (lwr_joint_motion)."""
    code, _, err = run_cli(
        capsys, "simulate", "lwr_joint_motion", *argv, "--out", str(tmp_path), "--no-progress"
    )
    assert code == 2
    assert_one_line_error(err, *words)


@pytest.mark.parametrize(
    "name, setting, words",
    [
        ("hand_box_circle", "time_step=0", ["time_step", "> 0", "SAP"]),
        ("hand_box_circle", "time_step=-0.005", ["time_step", "> 0"]),
        ("anymal_circle", "time_step=0", ["time_step", "> 0"]),
        ("planar4_ghc", "alphas=[.nan]", ["alphas[0]", "finite"]),
        ("hand_box_circle", "controller.state_source=true", ["state_source", "quote it"]),
        ("lwr_wiping", "wiping.table_mu=-0.2", ["wiping.table_mu", "≥ 0"]),
    ],
)
def test_scenario_specific_bad_values(name, setting, words, tmp_path, capsys):
    """Contact plants need a discrete step; NaN α, negative µ, an unquoted string: exit 2."""
    code, _, err = run_cli(
        capsys, "simulate", name, "--set", setting, "--out", str(tmp_path), "--no-progress"
    )
    assert code == 2
    assert_one_line_error(err, *words)


def test_allow_unstable_runs_a_negative_gain(tmp_path, capsys):
    """--allow-unstable accepts kp < 0 (a study of the unstable loop): it runs, exit 0."""
    code, _, err = run_cli(
        capsys,
        "simulate",
        "lwr_joint_motion",
        "--set",
        "controller.kp=[-1.0]",
        "--allow-unstable",
        "--duration",
        "0.05",
        "--out",
        str(tmp_path),
        "--no-progress",
    )
    assert code == 0, err
    strict_json(tmp_path / "metrics.json")


def test_scalar_gain_is_a_one_entry_list():
    """controller.kp=400 (a scalar for a list of floats) is accepted as [400.0]."""
    assert load_scenario("lwr_joint_motion", ["controller.kp=400"]).controller.kp == [400.0]


def test_exponent_without_a_dot_is_a_float():
    """1e9, 2E-3, 1e+2 are numbers (PyYAML alone reads "1e9" as a string), in --set and files."""
    scenario = load_scenario("lwr_joint_motion", ["controller.kp=[1e9, 2E-3, 1e+2]"])
    assert scenario.controller.kp == [1e9, 2e-3, 1e2]
    assert load_config(JointMotionScenario, text="duration: 1e1\n").duration == 10.0


def test_validation_runs_on_the_final_dataclass():
    """A value set after loading (as the CLI's --duration) is checked too."""
    scenario = load_scenario("lwr_joint_motion")
    scenario.motion.max_acceleration = math.inf
    with pytest.raises(ConfigError, match="motion.max_acceleration must be finite"):
        ValidateScenario(scenario)


# ------------------------------------------------------------------------ no hang


def test_a_loop_too_stiff_for_the_integrator_stops_with_an_error(tmp_path, capsys):
    """planar3 with λ_JM = 1e9 on RK3: SimulationError below the 1 µs minimum step, exit 2.

    (It crawled at ≈ 2.5e-9 s steps before.) The line repeats the settings in effect.
    """
    code, _, err = run_cli(
        capsys,
        "simulate",
        "planar3_reaching",
        "--duration",
        "1",
        "--set",
        "controller.priorities=[0.2,1e9,0.5,1.5,10,0.5,15,30,5]",
        "--set",
        "integrator=''",
        "--set",
        "stop_on_limits=false",
        "--out",
        str(tmp_path),
        "--no-progress",
    )
    assert code == 2
    assert_one_line_error(err, "stopped at t =", "minimum", "controller.priorities")


# ------------------------------------------------------------------------ CLI hygiene


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    """--out naming an existing file: exit 2, one line (it was a FileExistsError traceback)."""
    path = tmp_path / "README.md"
    path.write_text("x")
    code, _, err = run_cli(capsys, "simulate", "lwr_joint_motion", "--out", str(path))
    assert code == 2
    assert_one_line_error(err, "is an existing file")


def test_list_into_a_closed_pipe_is_quiet():
    """`primo list | head -1`: exit 0, nothing on stderr (it was a BrokenPipeError traceback)."""
    command = (
        f"{sys.executable} -m primo.diagrams list | {sys.executable} -c "
        '"import sys; sys.stdout.write(sys.stdin.readline())"; exit ${PIPESTATUS[0]}'
    )
    done = subprocess.run(["bash", "-c", command], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "models:"
    assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr


def test_ctrl_c_in_learn_prints_what_is_kept_and_the_resume_command(tmp_path, capsys, monkeypatch):
    """Ctrl-C during `primo learn`: exit 130 and one line with the roll-outs kept + --resume."""
    from primo.analysis.learning import loop

    (tmp_path / "results.jsonl").write_text('{"a": 1}\n{"a": 2}\n')

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(loop, "run_learning", interrupted)
    code, _, err = run_cli(capsys, "learn", "toy_reach", "--out", str(tmp_path))
    assert code == 130
    assert err.strip() == (
        f"primo: interrupted; 2 finished roll-outs are kept in {tmp_path}/results.jsonl; "
        f"continue with: primo learn toy_reach --resume --out {tmp_path}"
    )


def test_unexpected_exception_is_one_line_with_exit_1(capsys, monkeypatch):
    """A bug (not bad input) prints one 'internal error' line, exit 1, no traceback."""
    from primo.diagrams import simulate

    def broken(*args, **kwargs):
        raise KeyError("boom")

    monkeypatch.setattr(simulate, "RunSimulation", broken)
    monkeypatch.delenv("PRIMO_TRACEBACK", raising=False)
    code, _, err = run_cli(capsys, "simulate", "lwr_joint_motion")
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("primo: internal error") and "KeyError" in err


def test_config_file_is_loaded_with_the_same_schema_and_checks(tmp_path, capsys):
    """--config FILE runs a user's YAML; a typo in it names the key; a missing file: exit 2."""
    import yaml

    from primo.diagrams.registry import scenario_yaml

    data = yaml.safe_load(scenario_yaml("lwr_joint_motion").read_text())
    data.update(duration=0.05, controller={"kp": [100.0], "kd": [20.0]})
    good = tmp_path / "mine.yaml"
    good.write_text(yaml.safe_dump(data))
    code, out, err = run_cli(
        capsys, "simulate", "lwr_joint_motion", "--config", str(good), "--out", str(tmp_path / "o")
    )
    assert code == 0, err
    assert "simulated 0.05 s" in out
    bad = tmp_path / "typo.yaml"
    bad.write_text("controller: {kpp: [100.0]}\n")
    code, _, err = run_cli(capsys, "simulate", "lwr_joint_motion", "--config", str(bad))
    assert code == 2
    assert_one_line_error(err, "controller.kpp")
    code, _, err = run_cli(capsys, "simulate", "lwr_joint_motion", "--config", "nope.yaml")
    assert code == 2
    assert_one_line_error(err, "--config", "no such file")


def test_learn_draws_no_bars_into_a_pipe(tmp_path):
    """`primo learn … 2> file`: no tqdm bar in the file (bars only on a terminal)."""
    command = [
        sys.executable, "-m", "primo.diagrams", "learn", "toy_reach", "--episodes", "1", "--trials",
        "1", "--workers", "1", "--out", str(tmp_path),
    ]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "it/s" not in done.stderr and "\r" not in done.stderr
