"""Builder of ``lwr_joint_motion``: ruckig joint motion under the eq. 2.12 PD controller.

A robot follows a ruckig joint-space motion through posture targets under the joint-space
inverse-dynamics PD controller (thesis eq. 2.12).

Diagram (simulation)::

    (target schedule) ruckig ──position/velocity/acceleration──► controller ──torque──► plant
                                                     ▲                                      │
                                                     └────────────── state ◄────────────────┘

For linearization (``linearization=True``) the plant is continuous, the references are a
constant posture target (the equilibrium), and there is no logger. The step-time breakdown of
``primo bench demo`` (:mod:`primo.analysis.bench.demo_breakdown`) builds the simulation loop
without its signal loggers (``log_signals=False``) and with constant references holding the
initial posture instead of ruckig (``constant_references=True``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.joint_motion.schema import JointMotionScenario
from primo.systems.controllers.joint_pd import InverseDynamicsPdController
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect


@dataclass(kw_only=True)
class JointMotionBuilt(BuiltDiagram):
    """A built ``lwr_joint_motion`` loop with the facts its metrics need.

    Attributes:
        targets: the checked posture targets, one per row (n_targets × nq) [rad].
        segment_duration: the time each target is commanded before the next [s].
    """

    targets: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    segment_duration: float = 0.0


def _initial_q(scenario: JointMotionScenario, model) -> np.ndarray:
    q0 = np.asarray(scenario.initial_q, dtype=float) if scenario.initial_q else model.default_q
    if q0.shape != (model.plant.num_positions(),):
        raise ConfigError(
            f"initial_q must have {model.plant.num_positions()} entries, got {q0.size}",
            key="initial_q",
            value=scenario.initial_q,
        )
    return q0


def _targets(scenario: JointMotionScenario, nq: int) -> np.ndarray:
    targets = np.asarray(scenario.motion.targets, dtype=float)
    if targets.ndim != 2 or targets.shape[0] == 0 or targets.shape[1] != nq:
        raise ConfigError(
            f"motion.targets must be a non-empty list of {nq}-vectors",
            key="motion.targets",
            value=scenario.motion.targets,
        )
    return targets


def _check_within_limits(plant, targets: np.ndarray) -> None:
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    for k, q in enumerate(targets):
        if np.any(q < lower) or np.any(q > upper):
            raise ConfigError(
                f"motion.targets[{k}] = {q.tolist()} is outside the joint limits",
                key=f"motion.targets[{k}]",
                value=q.tolist(),
            )


def MakeJointMotionDiagram(
    scenario: JointMotionScenario,
    *,
    rerun_path: str | None = None,
    linearization: bool = False,
    log_signals: bool = True,
    constant_references: bool = False,
) -> JointMotionBuilt:
    """Builds the closed loop of the joint-motion scenario.

    Args:
        scenario: the typed scenario.
        rerun_path: where to write the ``.rrd`` recording (``None``: no rerun logger).
        linearization: build the continuous, constant-reference loop around the posture target
            ``scenario.linearize_target`` for Drake's ``Linearize`` instead.
        log_signals: add the state/torque/reference loggers the metrics read (simulation only;
            ``False`` for timing the loop without them).
        constant_references: the discrete loop with constant references holding the initial
            posture instead of the ruckig source (timing only: no loggers, no metrics).

    Raises:
        ConfigError: inconsistent scenario values.
        UnknownNameError: unknown model name.
    """
    builder = DiagramBuilder()
    time_step = 0.0 if linearization else scenario.time_step
    sim = models.load(scenario.model, builder=builder, time_step=time_step)
    ctrl_model = models.load(scenario.model)
    plant = sim.plant
    nq = plant.num_positions()
    targets = _targets(scenario, nq)
    _check_within_limits(plant, targets)
    q0 = _initial_q(scenario, sim)

    controller = builder.AddSystem(
        InverseDynamicsPdController(
            ctrl_model.plant, kp=scenario.controller.kp, kd=scenario.controller.kd
        )
    )
    Connect(builder, plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), plant.get_actuation_input_port())

    loggers = {}
    equilibrium = None
    if linearization or constant_references:
        q_eq = targets[scenario.linearize_target] if linearization else q0
        reference = {
            "position": builder.AddSystem(ConstantVectorSource(q_eq)),
            "velocity": builder.AddSystem(ConstantVectorSource(np.zeros(nq))),
            "acceleration": builder.AddSystem(ConstantVectorSource(np.zeros(nq))),
        }
        for name, source in reference.items():
            source.set_name(f"{name}_reference")
            Connect(builder, source.get_output_port(), controller.GetInputPort(f"{name}_desired"))
        if linearization:
            equilibrium = np.concatenate([q_eq, np.zeros(plant.num_velocities())])
    else:
        # Lazy: ruckig_source imports ruckig, unused by linearize.
        from primo.systems.sources.ruckig_source import RuckigTrajectorySource

        motion = scenario.motion
        v_max = motion.velocity_scale * plant.GetVelocityUpperLimits()
        # Target k is commanded from k·segment_duration on (ruckig's own schedule mode).
        schedule = [(k * motion.segment_duration, q) for k, q in enumerate(targets)]
        ruckig = builder.AddSystem(
            RuckigTrajectorySource(
                nq,
                max_velocity=v_max,
                max_acceleration=np.full(nq, motion.max_acceleration),
                max_jerk=np.full(nq, motion.max_jerk),
                dt=motion.period,
                initial_position=q0,
                targets=schedule,
            )
        )
        ruckig.set_name("ruckig")
        for name in ("position", "velocity", "acceleration"):
            Connect(builder, ruckig.GetOutputPort(name), controller.GetInputPort(f"{name}_desired"))
        period = scenario.logger.signal_period
        if log_signals:
            loggers["state"] = LogVectorOutput(plant.get_state_output_port(), builder, period)
            loggers["torque"] = LogVectorOutput(
                controller.get_torque_output_port(), builder, period
            )
            loggers["position_desired"] = LogVectorOutput(
                ruckig.GetOutputPort("position"), builder, period
            )
        if rerun_path is not None and scenario.logger.rerun:
            # Lazy: rerun's import (≈ 1.4 s) only when recording.
            from primo.systems.recording.rerun_logger import AddRerunLogger

            rerun = AddRerunLogger(
                builder,
                plant,
                sim.scene_graph,
                path=rerun_path,
                extra_ports={"position_desired": nq},
                **scenario.logger.rerun_options(),
            )
            Connect(builder, controller.get_torque_output_port(), rerun.GetInputPort("torque"))
            Connect(
                builder, ruckig.GetOutputPort("position"), rerun.GetInputPort("position_desired")
            )
            loggers["rerun"] = rerun

    diagram = builder.Build()
    diagram.set_name("lwr_joint_motion")
    return JointMotionBuilt(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        initial_q=q0 if not linearization else None,
        equilibrium=equilibrium,
        targets=targets,
        segment_duration=scenario.motion.segment_duration,
    )
