"""ANYmal's stance closed loop under the Ψ-shaped PIDC, for ``Linearize`` (issue 16 item 2).

Drake cannot differentiate through the discrete SAP contact solver, so, as for the hand
(:mod:`primo.diagrams.contact.linearization`), the closed loop is linearized on a *continuous*
chart whose stance feet are welded to the ground: the constrained dynamics M v̇ + h + J_cᵀλ = Bu,
J_c v̇ + J̇_c v = 0 (eq. 2.9, the stance rows J_c of eq. 2.32 in world, the KKT system of sec. 2.3)
in local coordinates z of the constraint's tangent space at the equilibrium x*
(:func:`primo.systems.dynamics.rigid_grasp_chart.MakeStanceChart`), closed by
:class:`~primo.systems.controllers.pidc.shaped_controller.ShapedPidcController` (AutoDiffXd) on the
true state with constant references at x*.

**The instant.** x* = [q*; 0]: the base at the standing pose p0 (+ ``torso_shift``) with the
standing orientation; the stance feet at their standing positions; a lifted foot (the leg not in
``stance_feet``) ``lift`` above its standing position. q*'s leg joints solve the feet's positions
with the base fixed (Newton per leg, :func:`stance_configuration`). The references are those of
x*: the torso pose (position p*, quaternion*), the swing task's point (its ``offset`` on the
foot) at x*, the leg posture at q*'s joints, all at rest; the feet push with ``contact_force``
each (the scenario's).

**Why x* is an equilibrium (exact model).** At v = 0 every task error, velocity and J̇v vanish
and q̈_b = M_c⁻¹Ṅ_c v = 0, so τ_i = 0 in (SP.4) and τ_u = h (SP.9); with the underactuation
resolved by the stance (rank UᵀQ₁ = 6 for 3 or 4 feet, (SP.13)) N_c τ = N_c τ_u = N_c h, hence
the constrained acceleration M_c⁻¹(N_c(τ − h) + Ṅ_c v) = 0 (eq. 2.47): ż(0) = 0 to rounding. The
welded contacts carry any λ, so x* need not be statically feasible for real contacts:
:func:`stance_forces` gives the feet's forces there (the unilateral check is the reader's).

Diagram::

    torso / swing-foot references (constants) ─┐
    contact_force_desired (constant) ───────────┤
    stance chart.state ─────────────────────────┴─► ShapedPidcController ─torque─► chart.actuation
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from primo import models
from primo.diagrams.anymal.build import LEGS, foot_normals
from primo.diagrams.anymal.schema import AnymalScenario
from primo.diagrams.anymal.shaped import feet_fixed_ik, leg_posture_spec, torso_pose_level
from primo.diagrams.contact.linearization import RigidGraspBuilt
from primo.systems.controllers.dynghc.task_spec import TaskSpec, make_task
from primo.systems.controllers.pidc.config import Contact
from primo.systems.controllers.pidc.shaped_controller import ShapedPidcController, task_levels
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect
from primo.systems.dynamics.model_terms import ModelTerms
from primo.systems.dynamics.rigid_grasp_chart import MakeStanceChart, world_point_rows
from primo.systems.numerics import linalg

SWING_TASK = "swing_foot"  # the swing-foot position task's name (as anymal_foot_lift's)
_KV = JacobianWrtVariable.kV

__all__ = [
    "SWING_TASK",
    "MakeShapedAnymalLinearizationDiagram",
    "StanceLinearizationBuilt",
    "midswap_priorities",
    "stance_configuration",
    "stance_forces",
    "strict_priorities",
]


@dataclass(kw_only=True)
class StanceLinearizationBuilt(RigidGraspBuilt):
    """The stance linearization loop; its state is the chart's local coordinates z (z = 0: x*).

    Attributes:
        stance_feet: the legs welded to the ground (e.g. ``("RF", "LH", "RH")``).
        priorities: the Ψ of the controller's levels (K × K).
        model: the chart's RobotModel (the true robot; the controller has its own copy).
    """

    stance_feet: tuple
    priorities: np.ndarray
    model: object


def strict_priorities(K: int) -> np.ndarray:
    """The strict Ψ of K levels in stack order (level 1 on top): α_{i,j} = 1, j < i (eq. 4.25)."""
    return np.tril(np.ones((K, K)), -1)


def midswap_priorities(K: int, i: int, j: int, alpha: float = 0.5) -> np.ndarray:
    """The strict Ψ of K levels with levels i, j part-way through a swap (eqs. 4.35–4.36).

    α_{j,i} = ``alpha`` (eq. 4.35; 0.5 at the midpoint of its cosine) and α_{i,j} = 1 − α
    (eq. 4.36); i < j are level indices (0-based), the other entries strict.
    """
    Psi = strict_priorities(K)
    Psi[j, i], Psi[i, j] = alpha, 1.0 - alpha
    return Psi


def stance_configuration(
    model, *, stance_feet, lift: float, torso_shift, lift_point=(0.0, 0.0, 0.0)
) -> np.ndarray:
    """q* of the instant: base at the standing pose + ``torso_shift``, the legs' joints solved.

    The stance feet's sole centres stay at their standing positions; the lifted leg's point
    ``lift_point`` (p_FP in its ``<leg>_FOOT`` frame [m]; default the sole centre) goes ``lift``
    [m] straight up from its standing position. The legs' joints by
    :func:`primo.diagrams.anymal.shaped.feet_fixed_ik` (Newton with the base fixed, to 1e-12 m).

    Raises:
        ConfigError: an unknown or repeated leg, fewer than three stance feet, or a foot target
            out of reach (Newton does not converge; key ``lift``).
    """
    stance_feet = tuple(stance_feet)
    if not set(stance_feet) <= set(LEGS) or len(set(stance_feet)) != len(stance_feet):
        raise ConfigError(
            f"stance_feet must be distinct legs of {LEGS}, got {stance_feet}",
            key="stance_feet",
            value=stance_feet,
        )
    if len(stance_feet) < 3:
        raise ConfigError(
            f"the stance needs ≥ 3 feet (6 passive base coordinates), got {stance_feet}",
            key="stance_feet",
            value=stance_feet,
        )
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, model.default_q)
    frames = [model.frame(f"{leg}_FOOT") for leg in LEGS]
    points = [
        np.zeros(3) if leg in stance_feet else np.asarray(lift_point, dtype=float) for leg in LEGS
    ]
    rise = np.array([0.0, 0.0, lift])
    targets = [
        frame.CalcPoseInWorld(context) @ p_FP + (0.0 if leg in stance_feet else rise)
        for leg, frame, p_FP in zip(LEGS, frames, points)
    ]
    q = np.array(model.default_q, dtype=float)
    q[4:7] += np.asarray(torso_shift, dtype=float)  # q = [quaternion, p_WB, legs] [m]
    plant.SetPositions(context, q)
    feet_fixed_ik(plant, context, frames, targets, points_F=points, iterations=30, key="lift")
    return plant.GetPositions(context)


def stance_forces(model, x_star, stance_feet, u) -> np.ndarray:
    """The feet's forces at x* under actuation u, from the KKT system of sec. 2.3 (b × 3) [N].

    M v̇ + h + J_cᵀλ = Bu, J_c v̇ + J̇_c v = 0 (eq. 2.9's sign: λ is the force the foot exerts
    on the ground; the ground pushes up when λ_z < 0).
    """
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(context, x_star)
    terms = ModelTerms(plant, context)
    feet = [model.frame(f"{leg}_FOOT") for leg in stance_feet]
    J_c, Jdot_v = world_point_rows(terms, feet, np.zeros(3))
    M, h = terms.mass_matrix(), terms.h()
    m, nv = J_c.shape[0], plant.num_velocities()
    K = np.block([[M, J_c.T], [J_c, np.zeros((m, m))]])
    rhs = np.concatenate([plant.MakeActuationMatrix() @ u - h, -Jdot_v])
    return linalg.solve(K, rhs)[nv:].reshape(-1, 3)


def _default_levels(model, scenario, stance_feet, swing_gains, posture_gains):
    levels = [torso_pose_level(scenario.controller)]
    lifted = [leg for leg in LEGS if leg not in stance_feet]
    if lifted:
        kp, kd = swing_gains
        levels.append(TaskSpec(SWING_TASK, frame=f"{lifted[0]}_FOOT", axes="xyz", kp=kp, kd=kd))
    levels.append(leg_posture_spec(model, *posture_gains))
    return levels


def MakeShapedAnymalLinearizationDiagram(
    scenario: AnymalScenario | None = None,
    *,
    stance_feet=LEGS,
    levels=None,
    priorities=None,
    lift: float = 0.05,
    lift_point=(0.0, 0.0, 0.0),
    torso_shift=(0.0, 0.0, 0.0),
    swing_gains=(400.0, 40.0),
    posture_gains=(25.0, 10.0),
    contact_force=None,
) -> StanceLinearizationBuilt:
    """The stance chart closed by the Ψ-shaped PIDC at the instant x* (module docstring).

    Args:
        scenario: the ANYmal scenario (model, mu, torso law and gains, ``contact_force``, the
            controller's ``base_mass_error``); None: the defaults (flat ground).
        stance_feet: the legs welded to the ground (3 or 4 of ``LEGS``); a missing leg is the
            lifted foot.
        levels: the task levels (None: torso pose ▷ [swing foot ▷] leg posture). Tasks named
            ``torso_position``, ``torso_orientation`` and :data:`SWING_TASK` get constant
            references at x*, a ``posture`` task the target q*'s joints.
        priorities: Ψ of the levels (None: strict in level order, :func:`strict_priorities`).
        lift: the lifted foot's height above its standing position [m].
        lift_point: the lifted foot's point that rises by ``lift``, p_FP in ``<leg>_FOOT`` [m]
            (the sole centre by default; :func:`stance_configuration`).
        torso_shift: the base's offset from the standing pose p0 at x* (world) [m].
        swing_gains: (kp [1/s²], kd [1/s]) of the default swing-foot PD (eq. 2.13).
        posture_gains: (kp [1/s²], kd [1/s]) of the default leg posture PD.
        contact_force: the stance feet's desired forces along −n [N], one for all or one per
            stance foot (None: the scenario's ``controller.contact_force``).

    Raises:
        ConfigError: bad stance feet, an unreachable foot target, bad levels.
    """
    scenario = AnymalScenario() if scenario is None else scenario
    stance_feet = tuple(stance_feet)
    model = models.load(scenario.model, mu=scenario.mu)  # the true robot (the chart's)
    ctrl_model = models.load(
        scenario.model, mu=scenario.mu, base_mass_scale=1.0 + scenario.controller.base_mass_error
    )
    q_star = stance_configuration(
        model, stance_feet=stance_feet, lift=lift, torso_shift=torso_shift, lift_point=lift_point
    )
    x_star = np.r_[q_star, np.zeros(model.plant.num_velocities())]
    if levels is None:
        levels = _default_levels(ctrl_model, scenario, stance_feet, swing_gains, posture_gains)
    levels = task_levels(levels)
    plant, context = ctrl_model.plant, ctrl_model.plant.CreateDefaultContext()
    plant.SetPositions(context, q_star)
    levels = [
        tuple(
            replace(s, target=tuple(q_star[make_task(plant, s).q_indices]))
            if s.kind == "posture"
            else s
            for s in level
        )
        for level in levels
    ]
    K = len(levels)
    Psi = strict_priorities(K) if priorities is None else np.asarray(priorities, dtype=float)
    normals = foot_normals(scenario.model)
    contacts = tuple(
        Contact(f"{leg}_FOOT", "point", tuple(normals[LEGS.index(leg)])) for leg in stance_feet
    )
    builder = DiagramBuilder()
    feet = [f"{leg}_FOOT" for leg in stance_feet]
    chart = builder.AddSystem(MakeStanceChart(model, x_star, feet))
    chart.set_name("anymal_stance_chart")
    controller = builder.AddSystem(ShapedPidcController(ctrl_model, levels, contacts, Psi))
    Connect(builder, chart.GetOutputPort("state"), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), chart.GetInputPort("actuation"))
    X_WB = ctrl_model.frame("base").CalcPoseInWorld(context)
    references = {
        ("torso_position", "position"): X_WB.translation(),
        ("torso_orientation", "position"): X_WB.rotation().ToQuaternion().wxyz(),
    }
    for spec in (s for level in levels for s in level):
        if spec.name == SWING_TASK:  # the task's point P = X_WF p_FP (spec.offset) at x*
            X_WF = ctrl_model.frame(spec.frame).CalcPoseInWorld(context)
            references[(SWING_TASK, "position")] = X_WF @ np.asarray(spec.offset, dtype=float)
    for (task, kind), value in list(references.items()):
        if task != "torso_orientation":
            references[(task, "velocity")] = references[(task, "acceleration")] = np.zeros(3)
    names = {s.name for level in levels for s in level}
    for (task, kind), value in references.items():
        if task in names:
            source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
            source.set_name(f"{task}.{kind}_constant")
            port = controller.get_reference_input_port(task, kind)
            Connect(builder, source.get_output_port(), port)
    if contact_force is None:
        contact_force = scenario.controller.contact_force
    forces = np.broadcast_to(np.asarray(contact_force, dtype=float), (len(stance_feet),))
    forces = builder.AddSystem(ConstantVectorSource(np.array(forces)))
    forces.set_name("contact_force_desired_constant")
    Connect(builder, forces.get_output_port(), controller.get_contact_force_desired_input_port())
    diagram = builder.Build()
    diagram.set_name(f"anymal_shaped_stance_{''.join(stance_feet)}")
    return StanceLinearizationBuilt(
        diagram=diagram,
        plant=chart,
        controller=controller,
        equilibrium=x_star,
        stance_feet=stance_feet,
        priorities=Psi,
        model=model,
    )
