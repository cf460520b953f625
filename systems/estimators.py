"""Object-state estimation under the rigid-grasp assumption (thesis sec. 5.3.1).

"The current object pose can be inferred based on the assumption of a rigid grasp with constant
relative transformation between end-effectors and object's center. Hence, the approach does
not rely on external sensors." :class:`ObjectStateEstimator` reconstructs the grasped object's
pose and twist from the fingertip positions and velocities only, and outputs the controller
model's state with the object's six virtual joints replaced by the estimate.

- **Pose**: the fingertip points p_OCᵢ (object frame) are recorded once at the grasp
  configuration; at run time the rigid transform X_WO that maps them best onto the measured
  p_WCᵢ (least squares, the Kabsch/Procrustes solution with the det-correction) is the estimate.
  Only positions are used: the controlled contacts are points (no contact moments,
  sec. 5.4.1), so a fingertip may rotate about its contact without the object moving, and the
  fingertip orientations carry no information about the object (the frame-based
  :func:`systems.object_dynamics.estimate_object_pose` assumes they do). Needs ≥ 3
  non-collinear contacts.
- **Twist**: [v_o; ω_o] from the fingertip velocities by least squares on G_aᵀẋ_o = J_a q̇
  (:func:`systems.object_dynamics.estimate_object_twist`).

With ``source="true"`` the simulated object's own state is passed through instead (for
comparison; both estimates are logged on the diagnostic outputs either way).

Float only: the linearization of the hand uses the true state (the estimator is exact on the
rigid-grasp manifold).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RotationMatrix
from pydrake.systems.framework import LeafSystem, ValueProducer
from scipy.linalg import lapack

from systems.contact import ContactError, grasp_matrix, partial_grasp_matrix
from systems.errors import UnknownNameError
from systems.object_dynamics import estimate_object_twist
from systems.ports import EvalFiniteVector

SOURCES = ("estimated", "true")
_FLIP = np.array([1.0, 1.0, -1.0])
_LEVI_CIVITA = np.array([np.cross(e, np.eye(3)).T.reshape(9) for e in np.eye(3)])  # S(r) = r @ ·
_dgesdd, _dgesv = lapack.dgesdd, lapack.dgesv


def fit_rigid_transform(p_A: np.ndarray, p_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R_WA, p_WA) minimizing Σ‖R p_Aᵢ + p − p_Wᵢ‖² over rotations (Kabsch with det fix).

    Args:
        p_A: points in frame A (n × 3), n ≥ 3 and not collinear.
        p_W: the same points measured in world (n × 3).

    Raises:
        ContactError: fewer than 3 points, or collinear points (rotation not observable).
    """
    p_A, p_W = np.asarray(p_A, float), np.asarray(p_W, float)
    if p_A.shape != p_W.shape or p_A.ndim != 2 or p_A.shape[0] < 3 or p_A.shape[1] != 3:
        raise ContactError(f"fit_rigid_transform: need ≥ 3 point pairs, got {p_A.shape}")
    c_A = p_A.sum(axis=0) / p_A.shape[0]
    return _kabsch(p_A - c_A, c_A, p_W)


def _kabsch(q_A: np.ndarray, c_A: np.ndarray, p_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`fit_rigid_transform` given the centroid c_A and the centered points q_A = p_A − c_A.

    Raises:
        ContactError: collinear points.
    """
    c_W = p_W.sum(axis=0) / p_W.shape[0]
    U, s, Vt, info = _dgesdd(q_A.T @ (p_W - c_W))  # H = Σ q_Aᵢ (p_Wᵢ − c_W)ᵀ; LAPACK svd
    if info != 0 or not s[1] > 1e-9 * max(s[0], 1e-300):
        raise ContactError("fit_rigid_transform: the points are collinear")
    V_Ut = Vt.T @ U.T
    d = np.sign(_det3(V_Ut)) or 1.0
    R = V_Ut if d > 0 else (Vt.T * _FLIP) @ U.T  # Vt.T diag(1, 1, d) Uᵀ
    return R, c_W - R @ c_A


def _det3(A: np.ndarray) -> float:
    """The determinant of a 3 × 3 matrix (rule of Sarrus, Python floats)."""
    (a, b, c), (d, e, f), (g, h, i) = A.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


class ObjectStateEstimator(LeafSystem):
    """Replaces the object's free-body state by its rigid-grasp estimate (module docstring).

    .. pydrake_system::

        name: ObjectStateEstimator
        input_ports:
        - plant_state
        output_ports:
        - state
        - object_pose_estimated
        - object_pose_true
        - object_position_error

    - ``plant_state``: the simulated plant's state [q; v] (same layout as ``model``).
    - ``state``: the controller model's state, object from the estimate (or the truth).
    - ``object_pose_estimated``/``object_pose_true`` (7): [p_WO (3); quaternion wxyz (4)].
    - ``object_position_error`` (1): ‖p_est − p_true‖ [m].

    Args:
        model: a RobotModel with the same state layout as the simulated plant (e.g. the
            controller's own model); its default_q (or ``grasp_q``) is the grasp configuration.
        contact_frames: task-frame names of the fingertips (≥ 3).
        object_frame: task-frame name of the object (a free body's frame at its CoM).
        source: ``"estimated"`` or ``"true"``.
        grasp_q: the configuration at which the grasp is recorded (default: model.default_q).
        offsets: per contact, the tracked point P in its frame, p_FoP_F [m] (default origin).

    Raises:
        UnknownNameError: an unknown frame or source.
        ContactError: fewer than 3 contacts or collinear contacts at the grasp.
    """

    def __init__(
        self,
        model,
        contact_frames: Sequence[str],
        object_frame: str,
        *,
        source: str = "estimated",
        grasp_q: np.ndarray | None = None,
        offsets: Sequence[Sequence[float]] | None = None,
    ):
        super().__init__()
        if source not in SOURCES:
            raise UnknownNameError("estimator source", source, SOURCES)
        self._source = source
        self._plant = model.plant
        self._context = self._plant.CreateDefaultContext()
        self._frames = [model.frame(name) for name in contact_frames]
        if len(self._frames) < 3:
            raise ContactError("ObjectStateEstimator: need at least 3 contacts")
        self._object = model.frame(object_frame)
        body = self._object.body()
        if not body.is_floating_base_body():
            raise ContactError(f"ObjectStateEstimator: {object_frame!r} is not a free body")
        self._q_start = body.floating_positions_start()
        self._v_start = self._plant.num_positions() + body.floating_velocities_start_in_v()
        self._bodies = [frame.body() for frame in self._frames]
        points = offsets if offsets is not None else [np.zeros(3)] * len(self._frames)
        if len(points) != len(self._frames):
            raise ContactError("ObjectStateEstimator: one offset per contact frame")
        self._offsets = [
            frame.GetFixedPoseInBodyFrame().multiply(np.asarray(p_FoP_F, dtype=float))
            for frame, p_FoP_F in zip(self._frames, points)
        ]
        self._offsets_B = np.array(self._offsets, dtype=float).reshape(-1, 3)  # p_BP per body
        q0 = model.default_q if grasp_q is None else np.asarray(grasp_q, float)
        self._plant.SetPositions(self._context, q0)
        X_WO = self._object.CalcPoseInWorld(self._context)
        p_WC = self._points()
        self._p_OC = (X_WO.rotation().matrix().T @ (p_WC - X_WO.translation()).T).T
        fit_rigid_transform(self._p_OC, p_WC)  # raises for collinear contacts
        self._A0 = np.zeros((len(self._frames), 3, 6))
        self._A0[:, :, :3] = np.eye(3)
        self._c_OC = self._p_OC.mean(axis=0)
        self._q_OC = self._p_OC - self._c_OC  # centered once (the fit's constant half)
        n = self._plant.num_positions() + self._plant.num_velocities()
        self._input = self.DeclareVectorInputPort("plant_state", n)
        self._cache = self.DeclareCacheEntry(
            "estimate",
            ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=self._calc),
            prerequisites_of_calc={self._input.ticket()},
        )
        ticket = {self._cache.ticket()}
        self._state = self.DeclareVectorOutputPort(
            "state", n, lambda c, o: o.SetFromVector(self._cache.Eval(c)[0]), ticket
        )
        self.DeclareVectorOutputPort(
            "object_pose_estimated", 7, lambda c, o: o.SetFromVector(self._cache.Eval(c)[1]), ticket
        )
        self.DeclareVectorOutputPort(
            "object_pose_true", 7, lambda c, o: o.SetFromVector(self._cache.Eval(c)[2]), ticket
        )
        self.DeclareVectorOutputPort(
            "object_position_error",
            1,
            lambda c, o: o.SetFromVector(
                [np.linalg.norm(self._cache.Eval(c)[1][:3] - self._cache.Eval(c)[2][:3])]
            ),
            ticket,
        )
        self.set_name("object_estimator")

    def source(self) -> str:
        """``"estimated"`` or ``"true"``."""
        return self._source

    def get_state_output_port(self):
        """Output ``state`` (the controller model's state)."""
        return self._state

    def get_plant_state_input_port(self):
        """Input ``plant_state``."""
        return self._input

    def _poses(self) -> np.ndarray:
        """[R_WB | p_WB] (b × 3 × 4) of the fingertip bodies at the context's state."""
        plant, context = self._plant, self._context
        return np.array(
            [plant.EvalBodyPoseInWorld(context, body).GetAsMatrix34() for body in self._bodies]
        )

    def _points(self, X: np.ndarray | None = None) -> np.ndarray:
        X = self._poses() if X is None else X
        return X[:, :, 3] + (X[:, :, :3] @ self._offsets_B[:, :, None])[:, :, 0]

    def estimate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_WO, R_WO, [v_o; ω_o]) estimated from the fingertips at the plant state x."""
        plant, context = self._plant, self._context
        plant.SetPositionsAndVelocities(context, x)
        X = self._poses()
        offset_W = (X[:, :, :3] @ self._offsets_B[:, :, None])[:, :, 0]  # R_WB p_BP
        p_WC = X[:, :, 3] + offset_W
        R_WO, p_WO = _kabsch(self._q_OC, self._c_OC, p_WC)
        # Tracked point velocities v_P = v_B + ω_B × (R_WB p_BP), stacked (Drake: V = [ω; v]).
        V_WB = np.array(
            [plant.EvalBodySpatialVelocityInWorld(context, b).get_coeffs() for b in self._bodies]
        )
        S_w = (V_WB[:, :3] @ _LEVI_CIVITA).reshape(-1, 3, 3)  # S(ω_B)
        V = V_WB[:, 3:] + (S_w @ offset_W[:, :, None])[:, :, 0]
        # Least squares on G_aᵀẋ_o = V (estimate_object_twist, in closed form for point
        # contacts: row block i is [I, −S(r_i)], r_i = p_Ci − p_O; tested equal).
        r = p_WC - p_WO
        b = r.shape[0]
        A = self._A0.copy()  # the [I, ·] blocks
        A[:, :, 3:] = -(r @ _LEVI_CIVITA).reshape(b, 3, 3)
        A = A.reshape(3 * b, 6)
        twist = _dgesv(A.T @ A, A.T @ V.reshape(-1))[2]
        return p_WO, R_WO, twist

    def estimate_with_kernels(self, x: np.ndarray) -> np.ndarray:
        """The twist of :meth:`estimate` via the grasp-matrix kernels (for tests)."""
        p_WO, _, _ = self.estimate(x)
        p_WC = self._points()
        V = []
        for body, offset in zip(self._bodies, self._offsets):
            V_WB = self._plant.EvalBodySpatialVelocityInWorld(self._context, body)
            r = self._plant.EvalBodyPoseInWorld(self._context, body).rotation().multiply(offset)
            V.append(V_WB.translational() + np.cross(V_WB.rotational(), r))
        G_a = grasp_matrix([partial_grasp_matrix(p - p_WO, point=True) for p in p_WC])
        return estimate_object_twist(G_a, np.concatenate(V))

    def _calc(self, context, value):
        x = EvalFiniteVector(self, self._input, context).copy()
        p_WO, R_WO, twist = self.estimate(x)
        quat = RotationMatrix(R_WO).ToQuaternion().wxyz()
        qs = self._q_start
        true_pose = np.concatenate([x[qs + 4 : qs + 7], x[qs : qs + 4]])
        estimated_pose = np.concatenate([p_WO, quat])
        out = x
        if self._source == "estimated":
            out = x.copy()
            out[qs : qs + 4] = quat
            out[qs + 4 : qs + 7] = p_WO
            vs = self._v_start
            out[vs : vs + 3] = twist[3:]  # Drake's free-body velocities: [ω_WO; v_WO]
            out[vs + 3 : vs + 6] = twist[:3]
        value.set_value((out, estimated_pose, true_pose))


__all__ = ["ObjectStateEstimator", "SOURCES", "fit_rigid_transform"]
