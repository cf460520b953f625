"""The soft-priority tick of G independent copies of one arm in one compiled call.

The learning experiments of thesis ch. 3 evaluate one priority vector λ on T goals, and an
episode evaluates several λ (eq. 3.2, sec. 3.1.2). Simulated one goal at a time, a goal costs
one Python controller tick and one Drake framework step per simulated step. Batched, G goals
(any mix of λ, targets and initial states) are G model instances of one ``MultibodyPlant`` and
one controller evaluates all of them per step: :func:`batched_objectives_tick` loops the
per-arm kernel :data:`primo.systems.controllers.soft.fast_objectives.objectives_tick` (the one
implementation of GC and the objectives, eq. 2.30) over the goals, so the batched torque of
goal g is bit for bit the torque the single-goal controller computes for the same state, λ
and target.

State layout (the one a ``MultibodyPlant`` of G identical fixed-base chains has, checked by
the builder): x = [q_0; …; q_{G−1}; v_0; …; v_{G−1}], each q_g, v_g of size n (the arm's
nv). The torques come out goal-major, τ = [τ_0; …; τ_{G−1}] (the plant's actuation order).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from primo.systems.controllers.soft.fast_objectives import FastObjectives, objectives_tick
from primo.systems.controllers.soft.objectives import ObjectiveParameters
from primo.systems.core.errors import ConfigError
from primo.systems.numerics.jit import jit


@jit
def batched_objectives_tick(
    codes, lam, x, active, model, ee_x_des, ee_v_des, gains, tau, regularization
):
    """τ_g = g_g + Σ_i λ_gi τ_gi (eq. 2.30, GC weight 1) for every active goal g; 0 otherwise.

    Args:
        codes: the K objective codes (FAST_CODES).
        lam: G × K priorities, one row per goal.
        x: the stacked plant state (module docstring layout), size 2 G n.
        active: G flags (nonzero: compute the goal; zero: τ_g = 0, regularization 0).
        model: :meth:`FastObjectives.model_arguments` (one arm).
        ee_x_des: G × m EE position references [m] (m = 0 without EE objectives).
        ee_v_des: G × m EE velocity references [m/s] (zero for a reaching target).
        gains: :meth:`FastObjectives.gain_arguments`.
        tau: G × n output torques [N·m].
        regularization: G output values Σ_i λ_gi ‖τ_gi‖ [N·m].
    """
    G, n = tau.shape
    K = codes.size
    weighted = np.empty((K + 1, n))
    x_g = np.empty(2 * n)
    (nodes_i, nodes_f, gravity_W, work, ee_bodies, ee_p_BP, ee_R_BF,
     M, g_scratch, J, Jdot_v, X_WP, H, A_G, p_WC, q_limits, v_limits, ee_rows) = model  # fmt: skip
    ee_kp, ee_kd, ee_saturation, me_gain, jm_gain = gains
    for g in range(G):
        if active[g] == 0.0:
            for j in range(n):
                tau[g, j] = 0.0
            regularization[g] = 0.0
            continue
        for j in range(n):
            x_g[j] = x[g * n + j]
            x_g[n + j] = x[G * n + g * n + j]
        regularization[g] = objectives_tick(
            codes, lam[g], x_g,
            nodes_i, nodes_f, gravity_W, work, ee_bodies, ee_p_BP, ee_R_BF,
            M, g_scratch, J, Jdot_v, X_WP, H, A_G, p_WC, q_limits, v_limits, ee_rows,
            ee_x_des[g], ee_v_des[g], ee_kp, ee_kd, ee_saturation, me_gain, jm_gain, weighted,
        )  # fmt: skip
        # The rows in order, as numpy's weighted.sum(axis=0) of the single-goal controller.
        for j in range(n):
            total = weighted[0, j]
            for k in range(1, K + 1):
                total += weighted[k, j]
            tau[g, j] = total


class BatchedObjectives:
    """GC + ``names`` for G goals on copies of one fixed-base chain (module docstring).

    Args:
        plant: one arm's float plant (the controller's model; every goal is a copy of it).
        names: the learned objectives, in λ order (K).
        params: the objective parameters (impedance EE terms; as :class:`FastObjectives`).
        goals: G, the number of copies.

    Raises:
        ModelError: the arm or the parameters are outside :class:`FastObjectives`.
        ConfigError: ``goals`` < 1.
    """

    def __init__(self, plant, names: Sequence[str], params: ObjectiveParameters, goals: int):
        if int(goals) < 1:
            raise ConfigError(f"a batch needs at least one goal, got {goals}", key="goals")
        self.fast = FastObjectives(plant, names, params)
        self.goals = int(goals)
        self.n = plant.num_velocities()
        self.K = len(names)
        self.m = len(self.fast._ee_rows) if self.fast.has_ee else 0
        self._model = self.fast.model_arguments()
        self._gains = self.fast.gain_arguments()
        self._zero_v_des = np.zeros((self.goals, self.m))

    def evaluate(
        self,
        x: np.ndarray,
        lam: np.ndarray,
        ee_x_des: np.ndarray,
        active: np.ndarray,
        ee_v_des: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(τ (G × n) [N·m], regularization (G) [N·m]) at the stacked state ``x``.

        Args:
            x: the plant state, size 2 G n (module docstring layout).
            lam: G × K priorities.
            ee_x_des: G × m EE position references [m].
            active: G flags; an inactive goal gets τ = 0.
            ee_v_des: G × m EE velocity references [m/s] (``None``: zero, a reaching target).
        """
        if ee_v_des is None:
            ee_v_des = self._zero_v_des
        tau = np.empty((self.goals, self.n))
        regularization = np.empty(self.goals)
        batched_objectives_tick(
            self.fast.codes,
            lam,
            x,
            active,
            self._model,
            ee_x_des,
            ee_v_des,
            self._gains,
            tau,
            regularization,
        )
        return tau, regularization


__all__ = ["BatchedObjectives", "batched_objectives_tick"]
