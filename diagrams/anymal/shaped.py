"""ANYmal standing under the Ψ-shaped PIDC (issue 16 item 1): an optional builder.

The closed loop of :mod:`primo.diagrams.anymal.build` (same SAP plant, same contacts, same torso
reference and pushing feet) with
:class:`~primo.systems.controllers.pidc.shaped_controller.ShapedPidcController` in place of
PIDC: the torso pose (position and orientation of the base, the thesis's operational space of
sec. 5.5.2, law and gains of ``scenario.controller``) on level 1 and, by default, a joint
posture of the 12 leg joints (PD toward the standing pose) on level 2, combined by Ψ (eq. 4.25)
inside the contact-consistent actuated space ((SP.8)–(SP.13)). No push is applied here and no
scenario YAML runs it yet; it is a builder for tests and studies.

Diagram::

    torso reference, quaternion₀, posture q₀ (constants) ─┐
    contact_force_desired (constant) ─────────────────────┤
    plant.state ──────────────────────────────────────────┴─► ShapedPidcController ─torque─► plant
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from primo import models
from primo.diagrams.anymal.build import (
    LEGS,
    AddAnymalPlant,
    AddTorsoReference,
    check_scenario,
    foot_normals,
)
from primo.diagrams.anymal.schema import AnymalScenario
from primo.diagrams.built import BuiltDiagram
from primo.systems.controllers.dynghc.task_spec import TaskSpec, make_task
from primo.systems.controllers.pidc.config import Contact
from primo.systems.controllers.pidc.shaped_controller import ShapedPidcController
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect

STRICT_TWO_LEVELS = ((0.0, 0.0), (1.0, 0.0))  # torso ▷ posture


@dataclass(kw_only=True)
class ShapedAnymalBuilt(BuiltDiagram):
    """The shaped-PIDC ANYmal loop.

    Attributes:
        p0: the torso position of the standing pose, world [m] (3).
        quaternion0: the torso orientation of the standing pose (w, x, y, z).
        base_frame: the simulated plant's ``base`` frame.
    """

    p0: np.ndarray
    quaternion0: np.ndarray
    base_frame: object


def torso_pose_level(controller) -> tuple[TaskSpec, TaskSpec]:
    """Level ``(torso_position, torso_orientation)`` of the base with ``controller``'s gains.

    ``controller``: an :class:`primo.diagrams.anymal.schema.AnymalControllerConfig` (its law,
    kp, kd for [x, y, z, rx, ry, rz]; impedance: K [N/m, N·m/rad], D [N·s/m, N·m·s/rad]).
    """
    kp, kd = list(controller.kp), list(controller.kd)
    return (
        TaskSpec("torso_position", frame="base", axes="xyz", kp=kp[:3], kd=kd[:3],
                 law=controller.law),
        TaskSpec("torso_orientation", kind="orientation", frame="base", kp=kp[3:], kd=kd[3:],
                 law=controller.law),
    )  # fmt: skip


def leg_posture_spec(model, kp: float = 25.0, kd: float = 10.0) -> TaskSpec:
    """A PD posture task of the actuated joints toward the model's default (standing) q.

    kp [1/s²], kd [1/s] (eq. 2.13).
    """
    plant = model.plant
    B = plant.MakeActuationMatrix()
    joints = tuple(int(v) for v in np.argmax(B, axis=0))
    spec = TaskSpec("posture", kind="posture", joints=joints, kp=kp, kd=kd)
    q_indices = make_task(plant, spec).q_indices
    return replace(spec, target=tuple(np.asarray(model.default_q)[q_indices]))


def feet_fixed_ik(
    plant,
    context,
    foot_frames,
    p_feet_W,
    *,
    points_F=None,
    iterations: int = 20,
    key: str = "feet",
) -> None:
    """Sets the leg joints of ``context`` so that the feet are at ``p_feet_W`` (Newton, in place).

    The floating base stays where ``context`` has it. Gauss–Newton on the stacked translational
    rows of the feet (eq. 2.32's J_c restricted to the actuated joints, which are the legs'
    revolute joints, so a velocity column is its position rate): Δq = −J⁺ r, until ‖r‖₂ <
    1e-12 m. Used by the foot lift's plan (:func:`primo.diagrams.anymal.foot_lift.plan_stance`)
    and the stance chart's instant
    (:func:`primo.diagrams.anymal.shaped_linearization.stance_configuration`).

    Args:
        plant: the float MultibodyPlant (ANYmal).
        context: its context; the leg positions are overwritten.
        foot_frames: the frames F whose points P are placed.
        p_feet_W: the targets of the points, world (one row per frame) [m].
        points_F: p_FP per frame [m] (None: the frames' origins).
        iterations: the most Newton steps.
        key: the scenario key the ConfigError names.

    Raises:
        ConfigError: ‖r‖₂ ≥ 1e-12 m after ``iterations`` steps, or a non-finite step (a target
            out of reach).
    """
    B = plant.MakeActuationMatrix()
    legs_v = np.argmax(B, axis=0)  # actuated velocity indices
    q_of_v = {}
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_velocities() == 1:
            q_of_v[joint.velocity_start()] = joint.position_start()
    legs_q = np.array([q_of_v[v] for v in legs_v])
    world = plant.world_frame()
    if points_F is None:
        points_F = np.zeros((len(foot_frames), 3))
    points_F = [np.asarray(p_FP, dtype=float) for p_FP in points_F]
    for step in range(iterations + 1):
        residual, rows = [], []
        for frame, p_FP, target in zip(foot_frames, points_F, p_feet_W):
            residual.append(frame.CalcPoseInWorld(context) @ p_FP - target)  # = p_WF at P = 0
            J = plant.CalcJacobianTranslationalVelocity(
                context, JacobianWrtVariable.kV, frame, p_FP, world, world
            )
            rows.append(J[:, legs_v])
        r = np.concatenate(residual)
        if np.linalg.norm(r) < 1e-12:
            return
        q = plant.GetPositions(context)
        if step == iterations or not np.all(np.isfinite(q)):
            break
        q[legs_q] -= np.linalg.lstsq(np.vstack(rows), r, rcond=None)[0]
        plant.SetPositions(context, q)
    raise ConfigError(
        f"the feet {[f.name() for f in foot_frames]} cannot reach their targets "
        f"{np.asarray(p_feet_W).round(4).tolist()} m (residual {np.linalg.norm(r):.3g} m after "
        f"{iterations} Newton steps)",
        key=key,
    )


def AddTorsoOrientationHold(builder, controller, quaternion0) -> ConstantVectorSource:
    """Adds the constant reference ``quaternion0`` (w, x, y, z) of the ``torso_orientation`` task.

    Connected to ``controller``'s ``torso_orientation.position_desired`` (its ω, α stay
    unconnected: at rest); returns the source (named ``torso_orientation_reference``).
    """
    orientation = builder.AddSystem(ConstantVectorSource(np.asarray(quaternion0, dtype=float)))
    orientation.set_name("torso_orientation_reference")
    Connect(
        builder,
        orientation.get_output_port(),
        controller.get_reference_input_port("torso_orientation"),
    )
    return orientation


def MakeShapedAnymalDiagram(
    scenario: AnymalScenario | None = None,
    *,
    levels=None,
    priorities=STRICT_TWO_LEVELS,
) -> ShapedAnymalBuilt:
    """Builds ANYmal on flat ground under :class:`ShapedPidcController` (module docstring).

    Args:
        scenario: the ANYmal scenario (plant, time step, torso reference, gains, contact force);
            None: the defaults with ``reference.kind = "hold"``. Its push is not applied.
        levels: the task levels (None: torso pose ▷ leg posture).
        priorities: Ψ of the levels (K × K).

    Raises:
        ConfigError: inconsistent scenario values or task levels.
    """
    if scenario is None:
        scenario = AnymalScenario()
        scenario.reference.kind = "hold"
    check_scenario(scenario)
    normals = foot_normals(scenario.model)
    builder = DiagramBuilder()
    sim = AddAnymalPlant(builder, scenario)
    ctrl_model = models.load(
        scenario.model, mu=scenario.mu, base_mass_scale=1.0 + scenario.controller.base_mass_error
    )
    plant = sim.plant
    if levels is None:
        levels = [torso_pose_level(scenario.controller), leg_posture_spec(ctrl_model)]
    contacts = tuple(
        Contact(f"{leg}_FOOT", "point", tuple(normals[i])) for i, leg in enumerate(LEGS)
    )
    controller = builder.AddSystem(
        ShapedPidcController(ctrl_model, levels, contacts, np.asarray(priorities, dtype=float))
    )
    Connect(builder, plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), plant.get_actuation_input_port())

    X_WB0 = sim.frame("base").CalcPoseInWorld(plant.CreateDefaultContext())
    p0 = np.asarray(X_WB0.translation(), dtype=float)  # [m]
    quaternion0 = X_WB0.rotation().ToQuaternion().wxyz()
    names = {spec.name for level in controller.task_levels() for spec in level}
    if "torso_position" in names:
        ports = AddTorsoReference(builder, scenario, p0)
        for kind, port in ports.items():
            Connect(builder, port, controller.get_reference_input_port("torso_position", kind))
    if "torso_orientation" in names:
        AddTorsoOrientationHold(builder, controller, quaternion0)
    forces = builder.AddSystem(
        ConstantVectorSource(np.full(len(LEGS), scenario.controller.contact_force))
    )
    forces.set_name("contact_force_desired")
    Connect(builder, forces.get_output_port(), controller.get_contact_force_desired_input_port())
    period = scenario.logger.signal_period
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, period)
    state_log.set_name("log_state")
    diagram = builder.Build()
    diagram.set_name("anymal_shaped_pidc")
    return ShapedAnymalBuilt(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers={"state": state_log},
        initial_q=np.asarray(sim.default_q, dtype=float),
        p0=p0,
        quaternion0=quaternion0,
        base_frame=sim.frame("base"),
    )
