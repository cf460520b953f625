"""Model terms of the rigid-body dynamics from a ``MultibodyPlant`` (thesis sec. 2.1).

Every controller evaluates these on **its own** plant and plant context (the controller's
model of the robot), never on the simulated plant. The plant may have any scalar type
(float, AutoDiffXd), so the same code serves simulation and Drake's ``Linearize``.

Conventions (thesis eq. 2.9, Drake's sign convention):

    M(q) v̇ + C(q, v) v = τ_g(q) + τ + Σ Jᵀ F,      h(q, v) = C(q, v) v − τ_g(q)

so that the thesis' "compensation for gravity and Coriolis" is ``h`` and the inverse
dynamics reads τ = M v̇ + h (eq. 2.9 without contact).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import Frame, JacobianWrtVariable


class ModelTerms:
    """Evaluates M, h, τ_g, Jacobians and J̇v on a plant context at a given state.

    Args:
        plant: a finalized ``MultibodyPlant_[T]`` (the controller's model).
        context: a context of that plant owned by the caller (typically the controller).
    """

    def __init__(self, plant, context):
        self.plant = plant
        self.context = context
        self.world = plant.world_frame()
        self.nq = plant.num_positions()
        self.nv = plant.num_velocities()

    def set_state(self, x: np.ndarray) -> None:
        """Sets q, v from the stacked state x = [q; v] (sizes nq + nv)."""
        self.plant.SetPositionsAndVelocities(self.context, x)

    def q(self) -> np.ndarray:
        """Generalized positions [rad, m]."""
        return self.plant.GetPositions(self.context)

    def v(self) -> np.ndarray:
        """Generalized velocities [rad/s, m/s]."""
        return self.plant.GetVelocities(self.context)

    def mass_matrix(self) -> np.ndarray:
        """Joint-space inertia M(q) (nv × nv) [kg·m², kg]."""
        return self.plant.CalcMassMatrix(self.context)

    def coriolis(self) -> np.ndarray:
        """C(q, v) v (nv) [N·m]."""
        return self.plant.CalcBiasTerm(self.context)

    def gravity_forces(self) -> np.ndarray:
        """τ_g(q), the generalized gravity forces (nv) [N·m]; gravity compensation is −τ_g."""
        return self.plant.CalcGravityGeneralizedForces(self.context)

    def h(self) -> np.ndarray:
        """Gravity and Coriolis compensation C(q, v) v − τ_g(q) (nv) [N·m] (thesis eq. 2.9)."""
        return self.coriolis() - self.gravity_forces()

    def jacobian_translational(
        self, frame: Frame, p_FoP_F=np.zeros(3), expressed_in: Frame | None = None
    ) -> np.ndarray:
        """J_v (3 × nv) of point P fixed in ``frame`` w.r.t. v, expressed in world (eq. 2.1)."""
        return self.plant.CalcJacobianTranslationalVelocity(
            self.context,
            JacobianWrtVariable.kV,
            frame,
            p_FoP_F,
            self.world,
            expressed_in or self.world,
        )

    def jacobian_spatial(
        self, frame: Frame, p_FoP_F=np.zeros(3), expressed_in: Frame | None = None
    ) -> np.ndarray:
        """J (6 × nv) of frame F shifted to P, rows [ω; v], expressed in world (eq. 2.1)."""
        return self.plant.CalcJacobianSpatialVelocity(
            self.context,
            JacobianWrtVariable.kV,
            frame,
            p_FoP_F,
            self.world,
            expressed_in or self.world,
        )

    def jdot_v_translational(self, frame: Frame, p_FoP_F=np.zeros(3)) -> np.ndarray:
        """J̇ v (3) of point P of ``frame``, in world [m/s²] (the bias term of eq. 2.2)."""
        return self.plant.CalcBiasTranslationalAcceleration(
            self.context, JacobianWrtVariable.kV, frame, p_FoP_F, self.world, self.world
        ).reshape(3)

    def jdot_v_spatial(self, frame: Frame, p_FoP_F=np.zeros(3)) -> np.ndarray:
        """J̇ v (6) of frame F shifted to P, rows [α; a], in world (the bias of eq. 2.2)."""
        return self.plant.CalcBiasSpatialAcceleration(
            self.context, JacobianWrtVariable.kV, frame, p_FoP_F, self.world, self.world
        ).get_coeffs()

    def position(self, frame: Frame, p_FoP_F=np.zeros(3)) -> np.ndarray:
        """p_WP (3) [m]."""
        return self.plant.CalcPointsPositions(self.context, frame, p_FoP_F, self.world).reshape(3)

    def pose(self, frame: Frame):
        """X_WF, the pose of ``frame`` in world."""
        return frame.CalcPoseInWorld(self.context)
