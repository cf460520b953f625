"""Joint-encoder noise (monitors.sensor_noise) and the hand's controller object-model error."""

import numpy as np
import pytest

from primo import models
from primo.diagrams.cli import main
from primo.systems.core.errors import ConfigError
from primo.systems.monitors.sensor_noise import GaussianStateNoise, joint_noise_std


def test_noise_statistics_and_determinism():
    """n_k: mean 0, σ per entry (4000 ticks: 5 % on σ, 4σ/√N on the mean), seeded, held.

    Same seed, same noise; held within a tick, new at the next one.
    """
    std = np.array([0.0, 0.01, 0.2])
    system = GaussianStateNoise(std, period=0.001, seed=7)
    samples = np.array([system.noise(k * 0.001) for k in range(4000)])
    np.testing.assert_array_equal(samples[:, 0], 0.0)
    np.testing.assert_allclose(samples[:, 1:].std(axis=0), std[1:], rtol=0.05)
    assert np.all(np.abs(samples[:, 1:].mean(axis=0)) < 4 * std[1:] / np.sqrt(4000))
    again = GaussianStateNoise(std, period=0.001, seed=7)
    np.testing.assert_array_equal(again.noise(0.0123), samples[12])
    np.testing.assert_array_equal(system.noise(0.0125), system.noise(0.0129))  # held in tick 12
    assert not np.array_equal(GaussianStateNoise(std, 0.001, seed=8).noise(0.0), samples[0])


def test_output_is_state_plus_noise():
    """state_measured = state + n_k, evaluated on a context at t = 0.0305 s (tick 30)."""
    std = np.full(4, 0.1)
    system = GaussianStateNoise(std, period=0.001, seed=1)
    context = system.CreateDefaultContext()
    context.SetTime(0.0305)
    x = np.array([1.0, -2.0, 0.5, 0.0])
    system.get_state_input_port().FixValue(context, x)
    out = system.get_state_measured_output_port().Eval(context)
    np.testing.assert_allclose(out, x + system.noise(0.030), atol=1e-15)


def test_only_encoder_joints_are_noisy():
    """On the hand, σ is nonzero on the 28 arm joints and 0 on the free object's 13 states."""
    plant = models.load("lwr_hand").plant
    std = joint_noise_std(plant, 0.001, 0.01)
    nq = plant.num_positions()
    assert np.count_nonzero(std[:nq]) == 28 and np.count_nonzero(std[nq:]) == 28
    assert set(std[:nq][std[:nq] > 0]) == {0.001} and set(std[nq:][std[nq:] > 0]) == {0.01}
    with pytest.raises(ConfigError, match="position_std"):
        joint_noise_std(plant, -1.0, 0.0)


def _hand_run(tmp_path, capsys, *settings):
    import json

    argv = ["simulate", "hand_box_circle", "--duration", "0.3", "--no-progress"]
    argv += ["--out", str(tmp_path)] + [a for s in settings for a in ("--set", s)]
    assert main(argv) == 0, capsys.readouterr().err
    return json.loads((tmp_path / "metrics.json").read_text())


def test_hand_runs_with_encoder_noise_and_a_model_error(tmp_path, capsys):
    """The hand takes sensor_noise.* and controller.object_mass_error / object_inertia_scale.

    The controller's object model is the true one + 1.5 kg (inertia × 2); noise changes the
    run reproducibly (same seed → same metrics).
    """
    from primo.diagrams.contact.build import MakeHandDiagram
    from primo.diagrams.registry import load_scenario

    scenario = load_scenario(
        "hand_box_circle",
        ["controller.object_mass_error=1.5", "controller.object_inertia_scale=2.0"],
    )
    built = MakeHandDiagram(scenario)
    context = built.diagram.CreateDefaultContext()
    source = built.diagram.GetSubsystemByName("object_model")
    model = source.get_output_port().Eval(source.GetMyContextFromRoot(context))
    body = built.plant.GetBodyByName("object")
    assert model[0] == pytest.approx(body.default_mass() + 1.5, abs=1e-12)
    inertia = body.default_spatial_inertia().CalcRotationalInertia().CopyToFullMatrix3()
    np.testing.assert_allclose(model[1:4], 2.0 * np.diag(inertia), rtol=1e-12)

    noisy = ["sensor_noise.position_std=1.0e-4", "sensor_noise.velocity_std=1.0e-3"]
    first = _hand_run(tmp_path / "a", capsys, *noisy)
    second = _hand_run(tmp_path / "b", capsys, *noisy)
    exact = _hand_run(tmp_path / "c", capsys)
    assert first["estimate_error_max"] == second["estimate_error_max"]
    assert first["estimate_error_max"] != exact["estimate_error_max"]
    code = main(["simulate", "hand_box_circle", "--set", "sensor_noise.velocity_std=-1"])
    assert code == 2 and "sensor_noise.velocity_std" in capsys.readouterr().err
