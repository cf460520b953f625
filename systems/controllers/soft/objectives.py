"""Objective controllers of the soft-priority mixture (thesis sec. 3.2, the controllers of [26]).

Each objective is a small kernel object that computes one torque vector τ_i ∈ R^nv from the
controller's own model (:class:`ObjectiveTerms`, a per-tick view of
:class:`primo.systems.dynamics.model_terms.ModelTerms` that evaluates shared model quantities once)
and, for
the end-effector objectives, the task reference. The mixer
(:mod:`primo.systems.controllers.soft.mixer`)
combines them as τ = Σ λ_i τ_i (eq. 2.30).

The thesis takes the objectives from its reference [26] and defines only JVL (eq. 3.3)
explicitly; the stored public corpora searched for [26] did not contain its text. Where the
thesis is silent we use the following definitions (all with the controller's MultibodyPlant;
g(q) = −τ_g(q) is the gravity compensation torque, ``h`` and τ_g as in
:mod:`primo.systems.dynamics.model_terms`):

====== ======================================================================================
name   τ_i (per unit priority)
====== ======================================================================================
GC     g(q) = −τ_g(q): joint-space gravity compensation (weight fixed to 1 by the mixer).
ME     −k_ME ∂(½‖g(q)‖²)/∂q = −k_ME (∂g/∂q)ᵀ g: minimum effort, descent on the squared
       gravity torque (``me_gain`` k_ME, default 1 /(N·m)).
       ∂g/∂q is the Hessian of the gravitational potential V (g = ∂V/∂q), computed in closed
       form for revolute chains
       (:func:`~primo.systems.controllers.soft.chain_model.gravity_torque_jacobian`), so it is
       exact for every scalar type (AutoDiffXd gives the exact second derivatives that
       ``Linearize`` needs).
JM     −k_JM M(q) q̇: joint momentum damping at the rate ``jm_gain`` k_JM (default 1 /s).
LM     −A_Lᵀ (A_L q̇): damping of the linear momentum l = A_L q̇ = m ċ (A_L = m J_com).
AM     −A_Kᵀ (A_K q̇): damping of the angular momentum about the CoM k = A_K q̇, with A_K the
       angular rows of the centroidal momentum matrix
       (:func:`~primo.systems.controllers.soft.chain_model.centroidal_momentum_matrix`).
JALP   joint angle limit repulsion, eq. 3.3 applied to the angles: for q_i < θ⁻_i,
       τ_i = ((q_i − θ⁻_i)/(q⁻_i − θ⁻_i))², for q_i > θ⁺_i, τ_i = −((q_i − θ⁺_i)/(q⁺_i − θ⁺_i))²,
       else 0; thresholds θ∓ = q∓ ± ``joint_limit_margin``.
JALD   −a_i(q) q̇_i with the activation a_i = ((q_i − θ_i)/(q_lim,i − θ_i))² of JALP: damping
       that fades in inside the limit zone.
JVLP   joint velocity limit repulsion, eq. 3.3 (and its mirror for the upper limit) with
       thresholds θ̇∓ = ``velocity_threshold_ratio`` · q̇∓.
JVLD   −a_i(q̇) q̇_i with the activation a_i of JVLP (damping inside the velocity band).
EEP    Jᵀ K x̃: the stiffness term of the impedance law eq. 2.16 (``ee_mode="impedance"``) or
       Jᵀ Λ K x̃, the position term of the operational-space law eq. 2.13
       (``ee_mode="operational_space"``), x̃ = x_des − x of the task point. With
       ``ee_saturation`` d > 0, x̃ is scaled by min(1, d/‖x̃‖) (an attractor whose pull is
       bounded by K d far from the target, so a distant target does not command accelerations
       beyond the joint velocity limits; our choice, the thesis does not give [26]'s law). With
       ``ee_feedforward`` it also carries Jᵀ Λ (ẍ_des − J̇ q̇) (the reference-acceleration part of
       eqs. 2.13/2.16 without h, which GC provides for gravity).
EED    Jᵀ D x̃̇ (impedance) or Jᵀ Λ D x̃̇ (operational space), x̃̇ = ẋ_des − ẋ.
====== ======================================================================================

Thesis Table 3.1 names the planar3 end-effector priorities KEP/KED (here EEP/EED) and its single
velocity-limit priority JVL (here JVLP, eq. 3.3 itself). Units: each τ_i is in N·m per unit
priority with the unit gains above (JAL/JVL P parts are 1 N·m at the limit; EE K, D default to
1 N/m, 1 N·s/m); the learned priorities carry the scale.

Model quantities come from the plant only (masses, CoMs, joint axes, Jacobians, M; ∂g/∂q and
the centroidal matrix from :mod:`primo.systems.controllers.soft.chain_model`); every objective
works for float and AutoDiffXd arrays (decisions on values only, via
:func:`primo.systems.core.scalar.values_of`). Float controllers on fixed-base revolute chains
evaluate all objectives of a tick in one compiled call instead
(:mod:`primo.systems.controllers.soft.fast_objectives`, on the kinematic forest; the same
formulas, tested against these classes).
"""

# No `from __future__ import annotations`: ObjectiveParameters is embedded in scenario schemas
# that yaml_load_typed reads, which needs real annotations.

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.tree import FrameIndex

from primo.systems.controllers.soft.chain_model import (
    CentroidalModel,
    ChainGeometry,
    GravityModel,
    centroidal_momentum_matrix,
    chain_geometry,
    gravity_torque_jacobian,
)
from primo.systems.controllers.tasks import (
    CartesianPositionTask,
    TaskState,
    task_inertia,
    task_torque,
)
from primo.systems.core.errors import ConfigError, ModelError, UnknownNameError
from primo.systems.core.scalar import values_of, zeros_like_scalar
from primo.systems.dynamics.model_terms import ModelTerms
from primo.systems.numerics import linalg

GRAVITY_COMPENSATION = "GC"
LEARNED_OBJECTIVES = ("ME", "JM", "LM", "AM", "JALP", "JALD", "JVLP", "JVLD", "EEP", "EED")
"""The objective names a priority vector can weight (GC is always present with weight 1)."""

_EE_MODES = ("impedance", "operational_space")


@dataclass
class ObjectiveParameters:
    """Parameters of the objectives (one set shared by all objectives of a controller)."""

    joint_limit_margin: float = 0.3  # JAL zone width θ⁻ − q⁻ = q⁺ − θ⁺ [rad]
    velocity_threshold_ratio: float = 0.7  # JVL thresholds θ̇∓ = ratio · q̇∓ (0 < ratio < 1)
    ee_frame: str = "tip"  # frame F of the end-effector point P (name in the controller plant)
    ee_point: list[float] = field(default_factory=list)  # p_FoP_F [m]; empty = frame origin
    ee_axes: str = "xyz"  # controlled world axes of the EE position, e.g. "yz" for planar3
    ee_kp: float = 1.0  # EE stiffness K per unit priority [N/m] (impedance) or [1/s²] (OS)
    ee_kd: float = 1.0  # EE damping D per unit priority [N·s/m] (impedance) or [1/s] (OS)
    ee_mode: str = "impedance"  # "impedance" (eq. 2.16 terms) or "operational_space" (eq. 2.13)
    ee_feedforward: bool = False  # add Jᵀ Λ (ẍ_des − J̇ q̇) to EEP
    ee_saturation: float = 0.0  # EEP pull saturates beyond this error distance [m] (0: linear)
    me_gain: float = 1.0  # ME scale k_ME: τ_ME = −k_ME (∂g/∂q)ᵀ g per unit priority [1/(N·m)]
    jm_gain: float = 1.0  # JM rate k_JM: τ_JM = −k_JM M q̇ per unit priority [1/s]

    def validate(self) -> None:
        """Raises ConfigError on an out-of-range parameter."""
        checks = (
            ("joint_limit_margin", self.joint_limit_margin > 0),
            ("velocity_threshold_ratio", 0 < self.velocity_threshold_ratio < 1),
            ("ee_kp", np.isfinite(self.ee_kp)),
            ("ee_kd", np.isfinite(self.ee_kd)),
            ("ee_saturation", np.isfinite(self.ee_saturation) and self.ee_saturation >= 0),
            ("me_gain", np.isfinite(self.me_gain) and self.me_gain >= 0),
            ("jm_gain", np.isfinite(self.jm_gain) and self.jm_gain >= 0),
        )
        for key, ok in checks:
            if not ok:
                raise ConfigError(
                    f"objective parameter {key} = {getattr(self, key)!r} is out of range",
                    key=key,
                    value=getattr(self, key),
                )
        if self.ee_mode not in _EE_MODES:
            raise UnknownNameError("ee_mode", self.ee_mode, _EE_MODES)


@dataclass
class EndEffectorReference:
    """The EE reference x_des, ẋ_des, ẍ_des (each of the task dimension) [m, m/s, m/s²]."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def limit_barrier(x: np.ndarray, lower, upper, theta_lower, theta_upper):
    """Eq. 3.3 and its mirror: (repelling value, activation) per component of x.

    For x_i < θ⁻_i: r = (x_i − θ⁻_i)/(x⁻_i − θ⁻_i), value r², activation r²; for x_i > θ⁺_i:
    r = (x_i − θ⁺_i)/(x⁺_i − θ⁺_i), value −r², activation r²; otherwise both 0. Infinite
    limits never activate. The branch is chosen on the values (same for AutoDiffXd).
    """
    values = values_of(x)
    if x.dtype != object:  # vectorized float path, the same formulas
        below, above = values < theta_lower, values > theta_upper
        if not (below.any() or above.any()):  # the common case: inside the free range
            zero = np.zeros(x.shape)
            return zero, zero
        with np.errstate(invalid="ignore", divide="ignore"):
            r_low = np.where(below, (x - theta_lower) / (lower - theta_lower), 0.0)
            r_up = np.where(above, (x - theta_upper) / (upper - theta_upper), 0.0)
        return r_low**2 - r_up**2, r_low**2 + r_up**2
    value = zeros_like_scalar(x.shape, x)
    activation = zeros_like_scalar(x.shape, x)
    for i in np.flatnonzero(values < theta_lower):
        r = (x[i] - theta_lower[i]) / (lower[i] - theta_lower[i])
        value[i], activation[i] = r * r, r * r
    for i in np.flatnonzero(values > theta_upper):
        r = (x[i] - theta_upper[i]) / (upper[i] - theta_upper[i])
        value[i], activation[i] = -(r * r), r * r
    return value, activation


# ----------------------------------------------------------------------------------------------
# Per-tick shared quantities
# ----------------------------------------------------------------------------------------------


class ObjectiveTerms:
    """One tick's model quantities, each evaluated at most once and shared by the objectives.

    Args:
        terms: the controller's ModelTerms, already set to the current state.
        ee_reference: the EE reference (or None when no EE objective is configured).
    """

    def __init__(self, terms: ModelTerms, ee_reference: EndEffectorReference | None = None):
        self.terms = terms
        self.ee_reference = ee_reference
        self._cache: dict[str, object] = {}
        self.v = terms.v()  # q̇, read once per tick [rad/s]

    def get(self, key: str, compute):
        """The cached value of ``key``, computed by ``compute()`` on first use this tick."""
        if key not in self._cache:
            self._cache[key] = compute()
        return self._cache[key]

    def gravity_compensation(self) -> np.ndarray:
        """g(q) = −τ_g(q) [N·m]."""
        return self.get("g", lambda: -self.terms.gravity_forces())

    def mass_matrix(self) -> np.ndarray:
        """M(q) [kg·m²]."""
        return self.get("M", self.terms.mass_matrix)

    def mass_matrix_inverse(self) -> np.ndarray:
        """M(q)⁻¹."""
        return self.get("M_inv", lambda: linalg.inv_spd(self.mass_matrix()))

    def chain_geometry(self, model: GravityModel) -> ChainGeometry:
        """The tick's :func:`chain_geometry` (shared by ME, LM and AM)."""
        return self.get("chain_geometry", lambda: chain_geometry(model, self.terms))


# ----------------------------------------------------------------------------------------------
# Objectives
# ----------------------------------------------------------------------------------------------


class Objective:
    """Base class: a named objective computing τ (nv) from the tick's ObjectiveTerms."""

    name = ""

    def torque(self, tick: ObjectiveTerms) -> np.ndarray:
        """τ_i (nv) [N·m per unit priority]."""
        raise NotImplementedError


class GravityCompensation(Objective):
    """GC: τ = g(q) = −τ_g(q), joint-space gravity compensation (sec. 3.2)."""

    name = "GC"

    def torque(self, tick):
        """g(q) [N·m]."""
        return tick.gravity_compensation()


class MinimumEffort(Objective):
    """ME: τ = −(∂g/∂q)ᵀ g(q), the negative gradient of ½‖g(q)‖² (closed-form ∂g/∂q)."""

    name = "ME"

    def __init__(self, plant, model: GravityModel | None = None, gain: float = 1.0):
        self._model = model or GravityModel(plant)
        self._gain = float(gain)

    def torque(self, tick):
        """−k_ME (∂g/∂q)ᵀ g [N·m per unit priority]."""
        model = self._model
        H = tick.get(
            "dg_dq",
            lambda: gravity_torque_jacobian(model, tick.terms, tick.chain_geometry(model)),
        )
        return -self._gain * (H.T @ tick.gravity_compensation())


class JointMomentum(Objective):
    """JM: τ = −k_JM M(q) q̇, damping of the joint momentum (rate k_JM per unit priority)."""

    name = "JM"

    def __init__(self, gain: float = 1.0):
        self._gain = float(gain)

    def torque(self, tick):
        """−k_JM M q̇."""
        return -self._gain * (tick.mass_matrix() @ tick.v)


class _MomentumDamping(Objective):
    rows = slice(0, 3)

    def __init__(self, plant, model: CentroidalModel | None = None):
        self._model = model or CentroidalModel(plant)

    def torque(self, tick):
        model = self._model
        A = tick.get(
            "A_G",
            lambda: centroidal_momentum_matrix(
                model,
                tick.terms,
                tick.chain_geometry(model.chain) if model.chain is not None else None,
            ),
        )
        A_part = A[self.rows]
        return -(A_part.T @ (A_part @ tick.v))


class LinearMomentum(_MomentumDamping):
    """LM: τ = −A_Lᵀ l with l = A_L q̇ = m ċ the linear momentum (A_L = m J_com)."""

    name = "LM"
    rows = slice(3, 6)


class AngularMomentum(_MomentumDamping):
    """AM: τ = −A_Kᵀ k with k = A_K q̇ the angular momentum about the CoM."""

    name = "AM"
    rows = slice(0, 3)


def joint_limits(plant) -> tuple[np.ndarray, np.ndarray]:
    """(q⁻, q⁺) [rad] of a fixed-base plant whose position and velocity indices agree.

    Raises:
        ModelError: nq ≠ nv, or a joint's position and velocity indices differ.
    """
    if plant.num_positions() != plant.num_velocities():
        raise ModelError("joint limit objectives need nq = nv (a fixed-base robot)")
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_velocities() and joint.position_start() != joint.velocity_start():
            raise ModelError(f"joint {joint.name()!r}: position and velocity indices differ")
    return (
        np.asarray(plant.GetPositionLowerLimits(), dtype=float),
        np.asarray(plant.GetPositionUpperLimits(), dtype=float),
    )


class _AngleLimit(Objective):
    def __init__(self, plant, margin: float):
        self.lower, self.upper = joint_limits(plant)  # q∓ [rad]
        self.theta_lower = self.lower + margin  # θ⁻ [rad]
        self.theta_upper = self.upper - margin  # θ⁺ [rad]
        narrow = np.flatnonzero(self.theta_lower >= self.theta_upper)
        if narrow.size:
            raise ConfigError(
                f"joint_limit_margin {margin} leaves no free range for joints {narrow.tolist()}",
                key="joint_limit_margin",
                value=margin,
            )

    def _barrier(self, tick):
        return tick.get(
            "jal",
            lambda: limit_barrier(
                tick.terms.q(), self.lower, self.upper, self.theta_lower, self.theta_upper
            ),
        )


class JointAngleLimitP(_AngleLimit):
    """JALP: eq. 3.3 on the joint angles (repelling from θ∓ = q∓ ± margin on)."""

    name = "JALP"

    def torque(self, tick):
        """The repelling term, 1 at the limit [N·m per unit priority]."""
        return self._barrier(tick)[0]


class JointAngleLimitD(_AngleLimit):
    """JALD: τ_i = −a_i(q) q̇_i, damping with JALP's activation a_i ∈ [0, 1] at the limit."""

    name = "JALD"

    def torque(self, tick):
        """−a(q) ⊙ q̇."""
        return -(self._barrier(tick)[1] * tick.v)


class _VelocityLimit(Objective):
    def __init__(self, plant, ratio: float):
        self.lower = np.asarray(plant.GetVelocityLowerLimits(), dtype=float)  # q̇⁻ [rad/s]
        self.upper = np.asarray(plant.GetVelocityUpperLimits(), dtype=float)  # q̇⁺ [rad/s]
        self.theta_lower = ratio * self.lower  # θ̇⁻ [rad/s]
        self.theta_upper = ratio * self.upper  # θ̇⁺ [rad/s]

    def _barrier(self, tick):
        return tick.get(
            "jvl",
            lambda: limit_barrier(
                tick.v, self.lower, self.upper, self.theta_lower, self.theta_upper
            ),
        )


class JointVelocityLimitP(_VelocityLimit):
    """JVLP: eq. 3.3 — ((q̇_i − θ̇⁻_i)/(q̇⁻_i − θ̇⁻_i))² below θ̇⁻, the mirror above θ̇⁺."""

    name = "JVLP"

    def torque(self, tick):
        """The eq. 3.3 repelling term [N·m per unit priority]."""
        return self._barrier(tick)[0]


class JointVelocityLimitD(_VelocityLimit):
    """JVLD: τ_i = −a_i(q̇) q̇_i, damping with JVLP's activation a_i."""

    name = "JVLD"

    def torque(self, tick):
        """−a(q̇) ⊙ q̇."""
        return -(self._barrier(tick)[1] * tick.v)


class _EndEffector(Objective):
    def __init__(self, plant, params: ObjectiveParameters, task: CartesianPositionTask | None):
        self.params = params
        self.task = task or make_ee_task(plant, params)

    def _state(self, tick) -> TaskState:
        reference = tick.ee_reference
        if reference is None:
            raise ConfigError(f"objective {self.name} needs an end-effector reference")
        return tick.get("ee_state", lambda: self._evaluate(tick, reference))

    def _evaluate(self, tick, reference) -> TaskState:
        # J̇q̇ (a Drake bias-acceleration call) is only needed by the feedforward term.
        if self.params.ee_feedforward:
            return self.task.Evaluate(
                tick.terms, reference.position, reference.velocity, reference.acceleration
            )
        task, terms = self.task, tick.terms
        J = terms.jacobian_translational(task.frame, task.p_FoP_F)[task.rows]
        x = terms.position(task.frame, task.p_FoP_F)[task.rows]
        xdot = J @ tick.v
        return TaskState(
            name=task.name,
            J=J,
            Jdot_v=None,  # not evaluated (no feedforward)
            x=x,
            xdot=xdot,
            error=np.asarray(reference.position).reshape(-1) - x,
            error_dot=np.asarray(reference.velocity).reshape(-1) - xdot,
            a_des=np.asarray(reference.acceleration).reshape(-1),
            kp=task.kp,
            kd=task.kd,
        )

    def _Lambda(self, tick, state: TaskState):
        return tick.get("ee_Lambda", lambda: task_inertia(state.J, tick.mass_matrix_inverse()))

    def _force(self, tick, state: TaskState, f):
        if self.params.ee_mode == "operational_space":
            return self._Lambda(tick, state) @ f
        return f


def make_ee_task(plant, params: ObjectiveParameters) -> CartesianPositionTask:
    """The EE position task of ``params`` on ``plant`` (gains from ee_kp, ee_kd)."""
    point = tuple(params.ee_point) if params.ee_point else (0.0, 0.0, 0.0)
    if not plant.HasFrameNamed(params.ee_frame):
        frames = [plant.get_frame(FrameIndex(i)).name() for i in range(plant.num_frames())]
        raise UnknownNameError("frame", params.ee_frame, frames)
    return CartesianPositionTask(
        "ee", plant, params.ee_frame, point, params.ee_axes, kp=params.ee_kp, kd=params.ee_kd
    )


class EndEffectorP(_EndEffector):
    """EEP: τ = Jᵀ K x̃ (eq. 2.16 stiffness) or Jᵀ Λ K x̃ (eq. 2.13); opt. Jᵀ Λ (ẍ_des − J̇ q̇)."""

    name = "EEP"

    def torque(self, tick):
        """Position-error term of the EE task."""
        state = self._state(tick)
        error = state.error
        d_sat = self.params.ee_saturation
        if d_sat > 0:  # F = K x̃ min(1, d_sat/‖x̃‖): a bounded attractor far from the target
            distance = float(np.linalg.norm(values_of(error)))
            if distance > d_sat:
                error = error * (d_sat / np.sqrt(error @ error))
        force = self._force(tick, state, state.kp * error)
        if self.params.ee_feedforward:
            force = force + self._Lambda(tick, state) @ (state.a_des - state.Jdot_v)
        return task_torque(state, force)


class EndEffectorD(_EndEffector):
    """EED: τ = Jᵀ D x̃̇ (eq. 2.16 damping) or Jᵀ Λ D x̃̇ (eq. 2.13)."""

    name = "EED"

    def torque(self, tick):
        """Velocity-error term of the EE task."""
        state = self._state(tick)
        return task_torque(state, self._force(tick, state, state.kd * state.error_dot))


def make_objectives(plant, names: Sequence[str], params: ObjectiveParameters) -> list[Objective]:
    """GC followed by the objectives ``names`` (in that order) for ``plant`` (any scalar type).

    Raises:
        UnknownNameError: a name not in :data:`LEARNED_OBJECTIVES` (GC is implicit).
        ConfigError: a repeated name or bad parameters.
    """
    params.validate()
    seen = set()
    for name in names:
        if name not in LEARNED_OBJECTIVES:
            raise UnknownNameError("objective", name, LEARNED_OBJECTIVES)
        if name in seen:
            raise ConfigError(f"objective {name!r} is listed twice", key="objectives", value=name)
        seen.add(name)
    chain = None
    if {"ME", "LM", "AM"} & seen:
        try:  # one revolute-chain model shared by ME and the momentum objectives
            chain = GravityModel(plant)
        except ModelError:
            if "ME" in seen:
                raise
    centroidal = CentroidalModel(plant, chain) if {"LM", "AM"} & seen else None
    ee_task = make_ee_task(plant, params) if {"EEP", "EED"} & seen else None
    factories = {
        "ME": lambda: MinimumEffort(plant, chain, params.me_gain),
        "JM": lambda: JointMomentum(params.jm_gain),
        "LM": lambda: LinearMomentum(plant, centroidal),
        "AM": lambda: AngularMomentum(plant, centroidal),
        "JALP": lambda: JointAngleLimitP(plant, params.joint_limit_margin),
        "JALD": lambda: JointAngleLimitD(plant, params.joint_limit_margin),
        "JVLP": lambda: JointVelocityLimitP(plant, params.velocity_threshold_ratio),
        "JVLD": lambda: JointVelocityLimitD(plant, params.velocity_threshold_ratio),
        "EEP": lambda: EndEffectorP(plant, params, ee_task),
        "EED": lambda: EndEffectorD(plant, params, ee_task),
    }
    return [GravityCompensation()] + [factories[name]() for name in names]


__all__ = [
    "GRAVITY_COMPENSATION",
    "LEARNED_OBJECTIVES",
    "AngularMomentum",
    "EndEffectorD",
    "EndEffectorP",
    "EndEffectorReference",
    "GravityCompensation",
    "JointAngleLimitD",
    "JointAngleLimitP",
    "JointMomentum",
    "JointVelocityLimitD",
    "JointVelocityLimitP",
    "LinearMomentum",
    "MinimumEffort",
    "Objective",
    "ObjectiveParameters",
    "ObjectiveTerms",
    "limit_barrier",
    "joint_limits",
    "make_ee_task",
    "make_objectives",
]
