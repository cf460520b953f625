"""The demo scenario end to end: simulate, record, measure, plot; and the CLI."""

import json

import numpy as np
import pytest

from primo.diagrams.cli import main
from primo.diagrams.registry import load_scenario
from primo.diagrams.simulate import RunSimulation


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """One full run of lwr_joint_motion (9 s simulated) into a temporary folder."""
    out = tmp_path_factory.mktemp("demo")
    metrics = RunSimulation("lwr_joint_motion", out=out, progress=False, quiet=True)
    return out, metrics


def test_demo_tracks_and_settles_below_1e_3_rad(demo_run):
    """After each motion settles the joint error is < 1e-3 rad; tracking of ruckig < 1e-2 rad."""
    _, metrics = demo_run
    assert len(metrics["settled_error_per_target"]) == 3
    assert metrics["settled_error_max"] < 1e-3
    assert metrics["final_error"] < 1e-3
    assert metrics["tracking_error_max"] < 1e-2


def test_demo_writes_recording_metrics_and_plot(demo_run):
    """The run leaves recording.rrd, metrics.json and a PNG plot in the output folder."""
    out, metrics = demo_run
    assert (out / "recording.rrd").stat().st_size > 10_000
    assert (out / "joint_motion.png").stat().st_size > 10_000
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["settled_error_max"] == pytest.approx(metrics["settled_error_max"])


def test_cli_simulate_with_overrides(tmp_path, capsys):
    """`primo simulate --duration --set --out` runs a short, modified demo and prints a summary."""
    code = main(
        [
            "simulate",
            "lwr_joint_motion",
            "--duration",
            "1.0",
            "--set",
            "logger.rerun=false",
            "--set",
            "motion.segment_duration=0.8",
            "--out",
            str(tmp_path),
            "--no-progress",
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "simulated 1 s" in out and "settled_error_max" in out
    assert not (tmp_path / "recording.rrd").exists()


def test_cli_linearize(tmp_path, capsys):
    """`primo linearize lwr_joint_motion` prints the stable verdict and writes poles."""
    assert main(["linearize", "lwr_joint_motion", "--out", str(tmp_path)]) == 0
    assert "asymptotically stable" in capsys.readouterr().out
    assert (tmp_path / "poles.png").exists() and (tmp_path / "eigenvalues.json").exists()
    # The poles written are those of the scenario's gains: per joint the roots of
    # s² + D s + K = 0 (eq. 2.12 with an exact model), computed here by numpy from the YAML.
    # Tolerance 1e-4 [1/s]: a double root splits by ≈ √ε·|λ| ≈ 3e-7 in rounding; a 10 % gain
    # error moves a pole by > 2.
    saved = json.loads((tmp_path / "eigenvalues.json").read_text())
    poles = np.sort_complex(
        np.array(saved["eigenvalues_real"]) + 1j * np.array(saved["eigenvalues_imag"])
    )
    controller = load_scenario("lwr_joint_motion").controller
    n = len(poles) // 2
    K = np.broadcast_to(controller.kp, n)
    D = np.broadcast_to(controller.kd, n)
    expected = np.sort_complex(np.concatenate([np.roots([1.0, d, k]) for k, d in zip(K, D)]))
    assert np.abs(poles - expected).max() < 1e-4
