"""The soft-priority objectives' float tick: GC and every objective in one compiled call.

The learning experiments (thesis ch. 3) run ~10⁵ closed-loop simulations. Per tick, the
objective classes of :mod:`primo.systems.controllers.soft.objectives` cost one Python/numpy
call per small operation (~150 calls, several hundred µs). For float plants that are
fixed-base revolute chains (welds allowed), :class:`FastObjectives` evaluates GC and all
objectives of eq. 2.30's sum in one numba function instead. Its rigid-body quantities come
from the project's kinematic forest (:mod:`primo.systems.dynamics.kinematic_forest`, one
walker for every controller): at (q, v = 0) :func:`forest_dynamics_kernel` gives M, h = −τ_g
= g (the gravity compensation GC), the EE point's Jacobian and position; for ME
:func:`forest_gravity_jacobian_kernel` gives ∂g/∂q, for LM/AM :func:`forest_centroidal_kernel`
the centroidal momentum matrix. The objective math on top (ME's −k (∂g/∂q)ᵀ g, JM's −k M q̇,
the momentum damping −A_partᵀ A_part q̇, the eq. 3.3 barriers of JAL/JVL, the impedance EE
terms of eq. 2.16 with the saturated pull) is the classes' formulas, written once here for
float arrays. tests/test_objectives.py holds it to the classes (1e-10) and to Drake.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from primo.systems.controllers.soft.objectives import (
    LEARNED_OBJECTIVES,
    EndEffectorReference,
    ObjectiveParameters,
    joint_limits,
    make_ee_task,
)
from primo.systems.core.errors import ModelError
from primo.systems.dynamics.forest_kernels import forest_dynamics_kernel
from primo.systems.dynamics.forest_post_passes import (
    forest_centroidal_kernel,
    forest_gravity_jacobian_kernel,
)
from primo.systems.dynamics.kinematic_forest import KinematicForest
from primo.systems.numerics.jit import jit

FAST_CODES = {name: code for code, name in enumerate(LEARNED_OBJECTIVES)}
"""Kernel code of each learned objective (its index in LEARNED_OBJECTIVES)."""

_ME, _JM, _LM, _AM, _JALP, _JALD, _JVLP, _JVLD, _EEP, _EED = range(10)


@jit
def _barrier_value(x, limits, value, activation):
    """Eq. 3.3 and its mirror per component, as ``limit_barrier`` (``limits``: q⁻, q⁺, θ⁻, θ⁺)."""
    for i in range(x.size):
        if x[i] < limits[2, i]:
            r = (x[i] - limits[2, i]) / (limits[0, i] - limits[2, i])
            value[i] = r * r
            activation[i] = r * r
        elif x[i] > limits[3, i]:
            r = (x[i] - limits[3, i]) / (limits[1, i] - limits[3, i])
            value[i] = -r * r
            activation[i] = r * r
        else:
            value[i] = 0.0
            activation[i] = 0.0


@jit
def _objectives_tick(
    codes, lam, x,
    nodes_i, nodes_f, gravity_W, work, ee_bodies, ee_p_BP, ee_R_BF,
    M, g, J, Jdot_v, X_WP, H, A_G, p_WC,
    q_limits, v_limits, ee_rows, ee_x_des, ee_v_des, ee_kp, ee_kd, ee_saturation,
    me_gain, jm_gain, weighted,
):  # fmt: skip
    """Fills ``weighted`` ((K+1) × nv) with [g; λ_1 τ_1; ...] (eq. 2.30); returns Σ_i λ_i ‖τ_i‖.

    ``M``, ``g``, ``J``, ``Jdot_v``, ``X_WP`` (the EE point, 0 or 1 of them), ``H`` (nv × nv),
    ``A_G`` (6 × nv) and ``p_WC`` (3) are the caller's scratch outputs of the forest kernels.
    """
    nv = x.size // 2
    q = x[:nv]
    v = x[nv:]
    K = codes.size
    need_H = False
    need_momentum = False
    for k in range(K):
        need_H = need_H or codes[k] == _ME
        need_momentum = need_momentum or codes[k] == _LM or codes[k] == _AM
    # At v = 0 the bias h = C v − τ_g (+ D v) is g = −τ_g, the gravity compensation GC.
    forest_dynamics_kernel(
        nodes_i, nodes_f, gravity_W, work, q, np.zeros(nv), ee_bodies, ee_p_BP, ee_R_BF,
        M, g, J, Jdot_v, X_WP,
    )  # fmt: skip
    if need_H:
        forest_gravity_jacobian_kernel(nodes_i, gravity_W, work, H)
    if need_momentum:
        forest_centroidal_kernel(nodes_i, nodes_f, work, A_G, p_WC)
    for i in range(nv):
        weighted[0, i] = g[i]
    m = ee_rows.size
    value = np.zeros(nv)
    activation = np.zeros(nv)
    tau = np.zeros(nv)
    f = np.zeros(max(m, 3))
    regularization = 0.0
    for kk in range(K):
        code = codes[kk]
        for i in range(nv):
            tau[i] = 0.0
        if code == _ME:  # −k_ME (∂g/∂q)ᵀ g (∂g/∂q symmetric)
            for i in range(nv):
                for j in range(nv):
                    tau[i] -= me_gain * H[i, j] * g[j]
        elif code == _JM:  # −k_JM M q̇
            for i in range(nv):
                for j in range(nv):
                    tau[i] -= jm_gain * M[i, j] * v[j]
        elif code == _LM or code == _AM:  # −A_partᵀ (A_part q̇), rows l (LM) or k_C (AM)
            row0 = 3 if code == _LM else 0
            for i in range(3):
                f[i] = 0.0
                for k in range(nv):
                    f[i] += A_G[row0 + i, k] * v[k]
            for k in range(nv):
                tau[k] = -(A_G[row0, k] * f[0] + A_G[row0 + 1, k] * f[1] + A_G[row0 + 2, k] * f[2])
        elif code == _JALP or code == _JALD:  # eq. 3.3 on q: the value, or −a(q) ⊙ q̇
            _barrier_value(q, q_limits, value, activation)
            for i in range(nv):
                tau[i] = value[i] if code == _JALP else -activation[i] * v[i]
        elif code == _JVLP or code == _JVLD:  # eq. 3.3 on q̇: the value, or −a(q̇) ⊙ q̇
            _barrier_value(v, v_limits, value, activation)
            for i in range(nv):
                tau[i] = value[i] if code == _JVLP else -activation[i] * v[i]
        else:  # EEP / EED (impedance, eq. 2.16): Jᵀ K x̃ (saturated pull) or Jᵀ D x̃̇
            if code == _EEP:
                d2 = 0.0
                for a in range(m):
                    f[a] = ee_x_des[a] - X_WP[0, ee_rows[a], 3]
                    d2 += f[a] * f[a]
                d = np.sqrt(d2)
                scale = ee_saturation / d if (ee_saturation > 0.0 and d > ee_saturation) else 1.0
                for a in range(m):
                    f[a] *= scale * ee_kp[a]
            else:
                for a in range(m):
                    xdot = 0.0
                    for k in range(nv):
                        xdot += J[ee_rows[a], k] * v[k]
                    f[a] = ee_kd[a] * (ee_v_des[a] - xdot)
            for k in range(nv):
                for a in range(m):
                    tau[k] += J[ee_rows[a], k] * f[a]
        norm = 0.0
        for i in range(nv):
            weighted[kk + 1, i] = lam[kk] * tau[i]
            norm += weighted[kk + 1, i] * weighted[kk + 1, i]
        regularization += np.sqrt(norm)
    return regularization


class FastObjectives:
    """The float tick of GC + ``names`` on a fixed-base revolute-chain plant (module docstring).

    Args:
        plant: the controller's float plant (fixed base; revolute and weld joints only).
        names: the learned objectives, in λ order.
        params: the objective parameters.

    Raises:
        ModelError: the plant has another joint type, a floating base or free bodies, is
            outside the kinematic forest (an
            :class:`~primo.systems.dynamics.forest_topology.UnsupportedForestError`), or the
            EE settings need the generic path (operational space, feedforward); the caller
            then uses the objective classes.
    """

    def __init__(self, plant, names: Sequence[str], params: ObjectiveParameters):
        if params.ee_mode != "impedance" or params.ee_feedforward:
            raise ModelError("the fast objective kernel supports impedance EE terms only")
        nv = plant.num_velocities()
        if plant.num_positions() != nv:
            raise ModelError("the fast objective kernel needs nq = nv (a fixed base)")
        for index in plant.GetJointIndices():  # the classes' closed forms are for revolute
            joint = plant.get_joint(index)
            if joint.type_name() not in ("revolute", "weld"):
                raise ModelError(
                    f"fast objective kernel: joint {joint.name()!r} is {joint.type_name()!r}"
                )
        # Damping is included so that such plants are accepted: at v = 0 it adds nothing.
        self.forest = KinematicForest.from_plant(plant, include_damping=True)
        self.codes = np.array([FAST_CODES[name] for name in names], dtype=np.int64)
        self.names = tuple(names)
        lower, upper = joint_limits(plant)
        margin, ratio = params.joint_limit_margin, params.velocity_threshold_ratio
        v_lower = np.asarray(plant.GetVelocityLowerLimits(), dtype=float)
        v_upper = np.asarray(plant.GetVelocityUpperLimits(), dtype=float)
        self._limits = (
            np.array([lower, upper, lower + margin, upper - margin]),
            np.array([v_lower, v_upper, ratio * v_lower, ratio * v_upper]),
        )
        self.has_ee = bool({"EEP", "EED"} & set(names))
        if self.has_ee:
            task = make_ee_task(plant, params)
            points = self.forest.points([task.frame], [task.p_FoP_F])
            self._ee_rows = np.array(task.rows, dtype=np.int64)
            self._ee_gains = (np.asarray(task.kp, float), np.asarray(task.kd, float))
        else:
            points = self.forest.points([])
            self._ee_rows = np.zeros(0, dtype=np.int64)
            self._ee_gains = (np.zeros(0), np.zeros(0))
        self._points = (points.bodies, points.p_BP, np.ascontiguousarray(points.R_BF))
        b = points.bodies.size
        # Scratch outputs of the forest kernels (one FastObjectives per controller, one thread).
        self._scratch = (
            np.zeros((nv, nv)),  # M
            np.zeros(nv),  # g
            np.zeros((3 * b, nv)),  # J of the EE point
            np.zeros(3 * b),  # J̇ v (unused: no feedforward)
            np.zeros((b, 3, 4)),  # X_WP of the EE point
            np.zeros((nv, nv)),  # ∂g/∂q
            np.zeros((6, nv)),  # A_G
            np.zeros(3),  # p_WC
        )
        self._zero_ref = np.zeros(len(self._ee_rows))
        self.ee_saturation = float(params.ee_saturation)
        self.me_gain, self.jm_gain = float(params.me_gain), float(params.jm_gain)

    def model_arguments(self) -> tuple:
        """The arguments of ``_objectives_tick`` after ``x`` up to ``ee_rows`` (inclusive).

        The forest arrays, the EE point, the scratch outputs, the limits and the EE rows: what
        is fixed by the model and the parameters (the batched tick of
        :mod:`primo.systems.controllers.soft.batched_objectives` passes them on).
        """
        return (*self.forest.arrays, *self._points, *self._scratch, *self._limits, self._ee_rows)

    def gain_arguments(self) -> tuple:
        """``_objectives_tick``'s arguments after ``ee_v_des``: EE gains, saturation, k_ME, k_JM."""
        return (*self._ee_gains, self.ee_saturation, self.me_gain, self.jm_gain)

    def evaluate(
        self, x: np.ndarray, lam: np.ndarray, reference: EndEffectorReference | None = None
    ) -> tuple:
        """(τ, weighted (K+1, nv), Σ_i λ_i ‖τ_i‖) at the state x = [q; q̇] (float)."""
        nv = x.size // 2
        weighted = np.empty((self.codes.size + 1, nv))
        if self.has_ee:
            x_des = np.asarray(reference.position, dtype=float)
            v_des = np.asarray(reference.velocity, dtype=float)
        else:
            x_des = v_des = self._zero_ref
        regularization = _objectives_tick(
            self.codes,
            np.asarray(lam, dtype=float),
            np.asarray(x, dtype=float),
            *self.model_arguments(),
            x_des,
            v_des,
            *self.gain_arguments(),
            weighted,
        )
        return weighted.sum(axis=0), weighted, float(regularization)


__all__ = ["FAST_CODES", "FastObjectives", "objectives_tick"]

objectives_tick = _objectives_tick
"""The compiled tick (GC + objectives of one state), for callers that batch it."""
