"""Tests over the whole model registry (dm_control style): every model × the eq. 2.12 loop."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from primo import models
from primo.systems.controllers.joint_pd import InverseDynamicsPdController
from primo.systems.core.errors import UnknownNameError
from primo.systems.core.ports import Connect

EXPECTED = {
    "planar2",
    "planar3",
    "planar4",
    "lwr",
    "lwr11",
    "coman_upper",
    "lwr_hand",
    "anymal",
    "anymal_ramp",
}


def _fully_actuated_fixed_base(name):
    plant = models.load(name).plant
    return plant.num_positions() == plant.num_velocities() == plant.num_actuators()


def test_registry_has_every_thesis_model():
    """The registry lists the thesis's robots; an unknown name lists the valid ones."""
    assert EXPECTED <= set(models.names())
    with pytest.raises(UnknownNameError, match="valid models: .*lwr"):
        models.load("kuka")


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_every_model_has_named_frames_limits_and_default_posture(name):
    """Each model has named task frames, finite default q inside its limits and effort limits."""
    model = models.load(name)
    plant = model.plant
    assert model.frames, f"{name} names no task frames"
    q0 = model.default_q
    assert q0.shape == (plant.num_positions(),) and np.all(np.isfinite(q0))
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    assert np.all(q0 >= lower - 1e-12) and np.all(q0 <= upper + 1e-12)
    assert plant.num_actuators() > 0
    assert np.all(np.isfinite(plant.GetEffortUpperLimits()))


def _hold_default_posture(name, duration=0.3):
    builder = DiagramBuilder()
    sim = models.load(name, builder=builder, time_step=1e-3)
    ctrl = models.load(name)
    plant = sim.plant
    controller = builder.AddSystem(InverseDynamicsPdController(ctrl.plant, kp=100.0, kd=20.0))
    Connect(builder, plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), plant.get_actuation_input_port())
    for port, value in (
        ("position_desired", sim.default_q),
        ("velocity_desired", np.zeros(plant.num_velocities())),
        ("acceleration_desired", np.zeros(plant.num_velocities())),
    ):
        source = builder.AddSystem(ConstantVectorSource(value))
        Connect(builder, source.get_output_port(), controller.GetInputPort(port))
    log = LogVectorOutput(plant.get_state_output_port(), builder, 1e-2)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    q_start = sim.default_q + 0.05 * np.random.default_rng(7).standard_normal(sim.default_q.size)
    q_start = np.clip(q_start, plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits())
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q_start)
    simulator.AdvanceTo(duration)
    names = [diagram.get_input_port(i).get_name() for i in range(diagram.num_input_ports())]
    assert all(names)
    return log.FindLog(context).data(), sim.default_q


@pytest.mark.parametrize("name", ["planar2", "planar3", "planar4", "lwr", "lwr11", "coman_upper"])
def test_eq_2_12_loop_on_every_fixed_base_model(name):
    """Eq. 2.12 on each fixed-base model: finite, deterministic, converging to the default q."""
    assert _fully_actuated_fixed_base(name)
    data, q0 = _hold_default_posture(name)
    again, _ = _hold_default_posture(name)
    assert np.all(np.isfinite(data))
    np.testing.assert_array_equal(data, again)
    nq = q0.size
    # Eq. 2.12 makes every joint error obey ë + 20 ė + 100 e = 0 (K = 100, D = 20: critically
    # damped, ω = 10 rad/s); from rest, e(t) = e₀ (1 + ω t) e^{−ω t}. The 1 ms discrete plant
    # and the 10 ms log follow it to ≈ ω·1 ms = 1 % of e₀: 3 % tolerance. K × 2 (ω = 14.1,
    # ζ = 0.71) is off by ≥ 20 % of e₀ at t = 0.3 s, a sign flip diverges.
    e0 = data[:nq, 0] - q0
    t = np.arange(data.shape[1]) * 1e-2
    expected = e0[:, None] * (1 + 10.0 * t) * np.exp(-10.0 * t)
    np.testing.assert_allclose(data[:nq] - q0[:, None], expected, atol=0.03 * np.abs(e0).max())


@pytest.mark.parametrize("registry_path", [
    "primo.models.registry:MODEL_REGISTRY",
    "primo.diagrams.registry:SCENARIO_REGISTRY",
    "primo.analysis.learning.registry:EXPERIMENT_REGISTRY",
])  # fmt: skip
def test_each_registry_declares_exactly_what_its_modules_define(registry_path):
    """Models, scenarios, experiments: one mechanism; declared names = each module's table."""
    import importlib

    module_name, attribute = registry_path.split(":")
    registry = getattr(importlib.import_module(module_name), attribute)
    assert registry.mismatches() == []
    for module_name, names in registry.modules.items():
        table = getattr(importlib.import_module(module_name), registry.table_name)
        for name in names:
            assert registry.get(name) is table[name]
    assert len(registry.names()) == len(set(registry.names())) > 0


def test_a_registry_reports_undeclared_and_missing_names_and_takes_run_time_entries():
    """Registry.mismatches names both directions; register() adds, refuses a taken name."""
    from primo.systems.core.errors import UnknownNameError
    from primo.systems.core.registry import Registry, RegistryError

    registry = Registry("model", "MODELS", {"primo.models.lwr": ("lwr", "no_such_arm")})
    assert registry.mismatches() == ["primo.models.lwr does not define model 'no_such_arm'"]
    assert Registry("model", "MODELS", {"primo.models.planar": ("planar2",)}).mismatches() == [
        "primo.models.planar defines undeclared model 'planar3'",
        "primo.models.planar defines undeclared model 'planar4'",
    ]
    with pytest.raises(RegistryError, match="no_such_arm"):
        registry.get("no_such_arm")
    with pytest.raises(UnknownNameError, match="lwr"):
        registry.get("lwr12")
    registry.register("mine", object)
    assert registry.get("mine") is object and registry.names() == ["lwr", "mine", "no_such_arm"]
    with pytest.raises(RegistryError, match="already registered"):
        registry.register("lwr", object)


def test_listing_scenarios_imports_no_scenario_module():
    """scenario_names() in a fresh process leaves every scenario module unimported."""
    import subprocess
    import sys

    code = (
        "import sys; from primo.diagrams.registry import SCENARIO_MODULES, scenario_names; "
        "scenario_names(); print([m for m in SCENARIO_MODULES if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
