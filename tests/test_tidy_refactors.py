"""The review leftovers of stop 23, factored once: each shared helper gives the old behaviour.

- ``anymal.build.check_time_step``: the one time-step check of every ANYmal builder.
- ``interference.psi_goals.dynghc_goal_scenario``: the one goal-scenario shape of the Ψ and swap
  goal simulations, against the fields the old functions replaced (written out here).
- ``contact.build.AddHandReferences`` / ``AddHandLoggers``: the hand and the re-grasp loops'
  shared wiring, read back from the built diagrams' connection maps and from logged samples.
"""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from primo.diagrams.anymal.build import MakeAnymalDiagram, check_time_step
from primo.diagrams.anymal.foot_lift import (
    MakeAnymalFootLiftDiagram,
    MakeAnymalFootLiftLinearizationDiagram,
)
from primo.diagrams.contact.build import MakeHandDiagram
from primo.diagrams.contact.regrasp import FINGERS, MakeHandRegraspDiagram
from primo.diagrams.interference.psi_goals import goal_scenario
from primo.diagrams.interference.swap_goals import swap_goal_scenario
from primo.diagrams.registry import load_scenario
from primo.systems.core.errors import ConfigError

BAD_STEPS = (0.0, -1e-3, math.nan, math.inf)  # [s]


@pytest.mark.parametrize("time_step", BAD_STEPS)
def test_every_anymal_builder_refuses_a_bad_time_step_with_the_same_error(time_step):
    """anymal_circle, anymal_foot_lift and its linearization raise check_time_step's error."""
    circle = dataclasses.replace(load_scenario("anymal_circle"), time_step=time_step)
    lift = dataclasses.replace(load_scenario("anymal_foot_lift"), time_step=time_step)
    with pytest.raises(ConfigError) as expected:
        check_time_step(circle)
    assert expected.value.key == "time_step"
    assert "> 0" in str(expected.value) and "SAP" in str(expected.value)
    for build, scenario in (
        (MakeAnymalDiagram, circle),
        (MakeAnymalFootLiftDiagram, lift),
        (MakeAnymalFootLiftLinearizationDiagram, lift),
    ):
        with pytest.raises(ConfigError) as error:
            build(scenario)
        assert error.value.key == "time_step"
        assert str(error.value) == str(expected.value)
    check_time_step(dataclasses.replace(circle, time_step=2.5e-3))  # a valid step passes


def test_psi_and_swap_goal_scenarios_replace_the_same_fields_as_before():
    """Goal keys replaced (the rest kept), one DynGHC weighting, no rerun, the caller's fields."""
    planar4 = load_scenario("planar4_ghc")
    goal = {"target_a": [0.3, 0.9], "initial_q": [0.1, 0.2, 0.3, 0.4]}
    psi = goal_scenario(planar4, goal)
    assert psi.target_a == [0.3, 0.9] and psi.initial_q == [0.1, 0.2, 0.3, 0.4]
    assert psi.target_b == list(planar4.target_b)
    assert psi.alphas == [0.0] and psi.weightings == ["dynghc"]
    assert psi.logger == dataclasses.replace(planar4.logger, rerun=False)
    untouched = {"target_a", "target_b", "initial_q", "alphas", "weightings", "logger"}
    for field in dataclasses.fields(planar4):
        if field.name not in untouched:
            assert getattr(psi, field.name) == getattr(planar4, field.name), field.name

    lwr = load_scenario("lwr_priority_swap")
    swap = swap_goal_scenario(lwr, {"elbow_target": [0.1, 0.2, 0.5]}, 0.4, 0.25)
    assert swap.elbow_target == [0.1, 0.2, 0.5] and swap.ee_target == list(lwr.ee_target)
    assert swap.weightings == ["dynghc"] and swap.transition_durations == [0.25]
    assert swap.transition_start == 0.4
    assert swap.logger == dataclasses.replace(lwr.logger, rerun=False)
    untouched = {"ee_target", "elbow_target", "weightings", "logger", "transition_start"}
    untouched.add("transition_durations")
    for field in dataclasses.fields(lwr):
        if field.name not in untouched:
            assert getattr(swap, field.name) == getattr(lwr, field.name), field.name
    assert planar4 == load_scenario("planar4_ghc") and lwr == load_scenario("lwr_priority_swap")

    for make, allowed in (
        (lambda g: goal_scenario(planar4, g), "(target_a, target_b, initial_q)"),
        (lambda g: swap_goal_scenario(lwr, g, 0.4, 0.25), "(ee_target, elbow_target)"),
    ):
        with pytest.raises(ConfigError, match=r"unknown goal keys \['target', 'zeta'\]") as error:
            make({"zeta": [0.0], "target": [0.0]})
        assert error.value.key == "target" and allowed in str(error.value)


def _source(diagram, system, port_name: str) -> tuple[str, str]:
    """(system name, output port name) that feeds ``system``'s input ``port_name``."""
    index = system.GetInputPort(port_name).get_index()
    source, output = diagram.connection_map()[(system, index)]
    return source.get_name(), source.get_output_port(output).get_name()


def _by_name(diagram, name: str):
    (system,) = [s for s in diagram.GetSystems() if s.get_name() == name]
    return system


@pytest.mark.parametrize("kind", ["hand_box_circle", "hand_regrasp"])
def test_hand_loops_share_the_reference_and_logger_wiring(kind, tmp_path):
    """The shared wiring: references into the PIDC, loggers of the same ports at one period."""
    scenario = load_scenario(kind, ["logger.rerun=true"])
    make = MakeHandDiagram if kind == "hand_box_circle" else MakeHandRegraspDiagram
    built = make(scenario, rerun_path=str(tmp_path / "run.rrd"))
    diagram, plant, controller = built.diagram, built.plant, built.controller
    loggers = built.loggers
    torque_source = _source(diagram, plant, plant.get_actuation_input_port().get_name())
    plant_name = plant.get_name()
    estimator = built.estimator.get_name() if kind == "hand_box_circle" else None
    expected = {
        "state": (plant_name, plant.get_state_output_port().get_name()),
        "torque": torque_source,
        "reference": ("object_reference", "position"),
    }
    if kind == "hand_box_circle":
        expected |= {
            "object_estimated": (estimator, "object_pose_estimated"),
            "object_true": (estimator, "object_pose_true"),
            "object_model": ("object_model", "y0"),
        }
        names = ("contact_force", "friction_margin", "friction_violation", "slip", "task_error")
        expected |= {name: (controller.get_name(), name) for name in names}
        rerun = {
            "object_position_desired": ("object_reference", "position"),
            "object_pose_estimated": (estimator, "object_pose_estimated"),
            "object_pose_true": (estimator, "object_pose_true"),
        }
        rerun |= {name: (controller.get_name(), name) for name in names[1:4]}
    else:
        schedule = built.schedule.get_name()
        estimator = _source(diagram, controller, "state")[0]
        expected |= {
            "object_true": (estimator, "object_pose_true"),
            "finger_desired": (built.finger_motion.get_name(), "position_desired"),
            "contact_force_desired": (schedule, "contact_force_desired"),
            "contact_active": (schedule, "contact_active"),
        }
        for name in FINGERS:
            port = plant.get_generalized_contact_forces_output_port(
                plant.GetModelInstanceByName(name)
            )
            expected[f"{name}.contact_torque"] = (plant_name, port.get_name())
        rerun = {name: (schedule, name) for name in ("contact_force_desired", "contact_active")}
        rerun["object_pose_true"] = (estimator, "object_pose_true")
        assert _source(diagram, controller, "object_model") == ("object_model", "y0")
    assert list(loggers) == [*expected, "rerun"]
    for name, source in expected.items():
        assert _source(diagram, loggers[name], "data") == source, name
    assert _source(diagram, loggers["rerun"], "torque") == torque_source
    for name, source in rerun.items():
        assert _source(diagram, loggers["rerun"], name) == source, name
    for name in ("position", "velocity", "acceleration"):
        desired = _source(diagram, controller, f"{name}_desired")
        assert desired == ("object_reference", name)
    assert _source(diagram, controller, "orientation_desired")[0] == "orientation_reference"
    orientation = _by_name(diagram, "orientation_reference")
    context = diagram.CreateDefaultContext()
    value = orientation.get_source_value(orientation.GetMyContextFromRoot(context)).value()
    np.testing.assert_array_equal(value, [1.0, 0.0, 0.0, 0.0])

    # One period for every logger: samples at 0, Δ, 2Δ after 2.5 Δ.
    built.set_initial_state(context)
    period = scenario.logger.signal_period
    Simulator(diagram, context).AdvanceTo(2.5 * period)
    for name, logger in loggers.items():
        if name != "rerun":
            times = logger.FindLog(context).sample_times()
            np.testing.assert_allclose(times, [0.0, period, 2 * period], atol=1e-12)
