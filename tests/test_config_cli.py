"""Typed scenario configs, overrides, and the CLI's error handling."""

import pytest

from primo.diagrams.cli import main
from primo.diagrams.config import load_config
from primo.diagrams.joint_motion.schema import JointMotionScenario
from primo.diagrams.registry import get_scenario, load_scenario, scenario_names
from primo.systems.core.errors import ConfigError, UnknownNameError


def test_yaml_typo_names_the_dotted_key():
    """A misspelled nested key raises ConfigError naming 'controller.kpp' and the valid keys."""
    with pytest.raises(ConfigError, match=r"controller\.kpp.*valid keys: kd, kp"):
        load_config(JointMotionScenario, text="controller: {kpp: [1.0]}\n")


def test_wrong_type_is_a_config_error():
    """A value of the wrong type raises ConfigError (from yaml_load_typed)."""
    with pytest.raises(ConfigError, match="'duration' expects a float"):
        load_config(JointMotionScenario, text="duration: [1, 2]\n")
    with pytest.raises(ConfigError):
        load_config(JointMotionScenario, text="duration: fast\n")


def test_overrides_are_typed_and_nested():
    """--set style overrides change nested fields with YAML-typed values."""
    scenario = load_scenario(
        "lwr_joint_motion", ["controller.kp=[100.0]", "duration=2.5", "motion.period=0.002"]
    )
    assert scenario.controller.kp == [100.0]
    assert scenario.duration == 2.5
    assert scenario.motion.period == 0.002
    with pytest.raises(ConfigError, match="nosuch"):
        load_scenario("lwr_joint_motion", ["motion.nosuch=1"])


def test_unknown_scenario_lists_valid_names():
    """An unknown scenario name raises UnknownNameError listing the valid ones."""
    with pytest.raises(UnknownNameError, match="lwr_joint_motion"):
        get_scenario("lwr_joint_moton")
    assert "lwr_joint_motion" in scenario_names()


def test_cli_reports_errors_without_traceback(capsys):
    """The CLI prints 'primo: error: ...' and exits 2 on a PrimoError."""
    assert main(["simulate", "no_such_scenario"]) == 2
    assert "unknown scenario 'no_such_scenario'" in capsys.readouterr().err


def test_cli_list_shows_models_and_scenarios(capsys):
    """`primo list` prints every registered model and scenario."""
    from primo import models

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in models.names() + scenario_names():
        assert name in out


def test_cli_learn_runs_a_short_job_and_resumes_it(tmp_path, capsys):
    """`primo learn toy_reach` ends with 'improvement: X.XX'; a second run with --resume.

    The resumed run replays the stored roll-outs: the same results file (appended to at most),
    the same improvement line.
    """
    import json

    argv = ["learn", "toy_reach", "--episodes", "1", "--trials", "1", "--workers", "1"]
    argv += ["--out", str(tmp_path), "--no-progress"]
    assert main(argv) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("improvement: ")
    results = (tmp_path / "results.jsonl").read_text()
    assert main(argv + ["--resume"]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1] == last
    assert (tmp_path / "results.jsonl").read_text().startswith(results)
    kinds = [json.loads(line).get("kind") for line in results.splitlines()]
    assert kinds.count("rollout") > 0


def test_cli_learn_with_an_unreachable_scheduler_is_one_line(tmp_path, capsys):
    """`primo learn … --scheduler tcp://127.0.0.1:1`: exit 2, one line naming the address."""
    argv = ["learn", "toy_reach", "--episodes", "1", "--trials", "1"]
    argv += ["--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path), "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("primo: error: ") and "127.0.0.1:1" in err[0]


def test_cli_unknown_benchmark(capsys):
    """`primo bench nope` lists the valid benchmarks."""
    assert main(["bench", "nope"]) == 2
    assert "valid benchmarks" in capsys.readouterr().err


def test_cli_analyze_stability_map(tmp_path, capsys):
    """`primo analyze stability-map planar4` sweeps α_AB and reports both weightings stable."""
    assert (
        main(["analyze", "stability-map", "planar4", "--alphas", "3", "--out", str(tmp_path)]) == 0
    )
    out = capsys.readouterr().out
    assert "dynghc" in out and "ghc" in out and "stable everywhere" in out
    assert (tmp_path / "stability_map.png").exists()
    assert main(["analyze", "nonsense", "planar4"]) == 2
