"""Object-state estimation under the rigid-grasp assumption (thesis sec. 5.3.1).

"The current object pose can be inferred based on the assumption of a rigid grasp with constant
relative transformation between end-effectors and object's center. Hence, the approach does
not rely on external sensors." :class:`ObjectStateEstimator` reconstructs the grasped object's
pose and twist from the fingertip positions and velocities only, and outputs the controller
model's state with the object's six virtual joints replaced by the estimate.

- **Pose**: the fingertip points p_OCᵢ (object frame) are recorded once at the grasp
  configuration; at run time the rigid transform X_WO that maps them best onto the measured
  p_WCᵢ (least squares over rotations: the Kabsch/Procrustes problem, solved by Horn's
  unit-quaternion method in :func:`rigid_grasp_estimate_kernel`) is the estimate.
  Only positions are used: the controlled contacts are points (no contact moments,
  sec. 5.4.1), so a fingertip may rotate about its contact without the object moving, and the
  fingertip orientations carry no information about the object (the frame-based
  :func:`primo.systems.controllers.pidc.object_dynamics.estimate_object_pose` assumes they do).
  Needs ≥ 3
  non-collinear contacts.
- **Twist**: [v_o; ω_o] from the fingertip velocities by least squares on G_aᵀẋ_o = J_a q̇
  (:func:`primo.systems.controllers.pidc.object_dynamics.estimate_object_twist`).

With ``source="true"`` the simulated object's own state is passed through instead (for
comparison; both estimates are logged on the diagnostic outputs either way).

Float only: the linearization of the hand uses the true state (the estimator is exact on the
rigid-grasp manifold).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from primo.systems.controllers.pidc.contact import (
    ContactError,
    grasp_matrix,
    partial_grasp_matrix,
)
from primo.systems.controllers.pidc.object_dynamics import estimate_object_twist
from primo.systems.core.errors import UnknownNameError
from primo.systems.core.ports import EvalFiniteVector
from primo.systems.dynamics.forest_kernels import _quaternion_rotation, forest_points_kernel
from primo.systems.dynamics.forest_topology import UnsupportedForestError
from primo.systems.dynamics.kinematic_forest import KinematicForest
from primo.systems.numerics import compiled
from primo.systems.numerics.jit import njit

SOURCES = ("estimated", "true")
_LEVI_CIVITA = np.array([np.cross(e, np.eye(3)).T.reshape(9) for e in np.eye(3)])  # S(r) = r @ ·


def fit_rigid_transform(p_A: np.ndarray, p_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R_WA, p_WA) minimizing Σ‖R p_Aᵢ + p − p_Wᵢ‖² over rotations.

    The minimizer of the Kabsch/Procrustes problem (SVD with the det-correction), computed by
    Horn's quaternion method in :func:`rigid_grasp_estimate_kernel`.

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
    R, p, twist, quat = np.zeros((3, 3)), np.zeros(3), np.zeros(6), np.zeros(4)
    if rigid_grasp_estimate_kernel(p_A - c_A, c_A, p_W, np.zeros_like(p_W), R, p, twist, quat):
        raise ContactError("fit_rigid_transform: the points are collinear")
    return R, p


@njit
def rigid_grasp_estimate_kernel(q_OC, c_OC, p_WC, v_WC, R_out, p_out, twist_out, quat_out):
    """Status; R_WO, p_WO, [v_o; ω_o], quaternion (w ≥ 0) of R_WO into the outputs (numba).

    The pose minimizing Σ‖R p_OCᵢ + p − p_WCᵢ‖² over rotations (the problem of
    :func:`fit_rigid_transform`, there by Kabsch's SVD with the det-correction), here by Horn's
    unit-quaternion solution (B. K. P. Horn, "Closed-form solution of absolute orientation
    using unit quaternions", JOSA A 4(4), 1987): the quaternion is the eigenvector of the
    largest eigenvalue of the symmetric 4 × 4 matrix built from H = Σ q_OCᵢ (p_WCᵢ − c_W)ᵀ
    (q_OC = p_OC − c_OC the centered points in the object frame, c_OC their centroid). Its
    eigenvalue gap is 2 (s₂ + sign(det H) s₃) (s the singular values of H), zero for collinear
    points. The twist is that of :meth:`ObjectStateEstimator.estimate`: least squares on
    G_aᵀẋ_o = V with row blocks [I, −S(r_i)], r_i = p_WCi − p_WO, through the 6 × 6 normal
    equations (Cholesky). Returns 1: the rotation is not observable (collinear points; the
    outputs are not written); 0: ok. (Outputs are arguments: boxing returned arrays costs
    ≈ 1.5 µs each.)
    """
    n = p_WC.shape[0]
    c_W = np.zeros(3)
    for i in range(n):
        c_W += p_WC[i]
    c_W /= n
    H = np.zeros((3, 3))  # Σ q_Aᵢ (p_Wᵢ − c_W)ᵀ
    for i in range(n):
        for a in range(3):
            for b in range(3):
                H[a, b] += q_OC[i, a] * (p_WC[i, b] - c_W[b])
    (xx, xy, xz), (yx, yy, yz), (zx, zy, zz) = (
        (H[0, 0], H[0, 1], H[0, 2]),
        (H[1, 0], H[1, 1], H[1, 2]),
        (H[2, 0], H[2, 1], H[2, 2]),
    )
    K = np.array(
        [
            [xx + yy + zz, yz - zy, zx - xz, xy - yx],
            [yz - zy, xx - yy - zz, xy + yx, zx + xz],
            [zx - xz, xy + yx, -xx + yy - zz, yz + zy],
            [xy - yx, zx + xz, yz + zy, -xx - yy + zz],
        ]
    )
    w, V = compiled.symmetric_eigen_jacobi(K)
    top, second = 0, 1
    if w[1] > w[0]:
        top, second = 1, 0
    for k in range(2, 4):
        if w[k] > w[top]:
            top, second = k, top
        elif w[k] > w[second]:
            second = k
    size = 0.0
    for a in range(3):
        for b in range(3):
            size += H[a, b] * H[a, b]
    if not w[top] - w[second] > 2e-9 * math.sqrt(size):
        return 1
    R, p = R_out, p_out
    qw, qx, qy, qz = V[0, top], V[1, top], V[2, top], V[3, top]
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if qw < 0.0:  # the canonical sign (w ≥ 0), as Drake's RotationMatrix.ToQuaternion
        norm = -norm
    qw, qx, qy, qz = qw / norm, qx / norm, qy / norm, qz / norm
    quat_out[0], quat_out[1], quat_out[2], quat_out[3] = qw, qx, qy, qz
    entries = _quaternion_rotation(qw, qx, qy, qz)
    for a in range(3):
        for b in range(3):
            R[a, b] = entries[3 * a + b]
    for a in range(3):
        p[a] = c_W[a] - R[a, 0] * c_OC[0] - R[a, 1] * c_OC[1] - R[a, 2] * c_OC[2]
    # Normal equations of A x = V, A's row block i = [I, −S(r_i)]: AᵀA = [[n I, −ΣS], [ΣS, ΣSᵀS]]
    # (S(r)ᵀ = −S(r), SᵀS = ‖r‖² I − r rᵀ), AᵀV = [Σ v_i; Σ r_i × v_i].
    N = np.zeros((6, 6))
    rhs = np.zeros(6)
    r_sum = np.zeros(3)
    for i in range(n):
        r0, r1, r2 = p_WC[i, 0] - p[0], p_WC[i, 1] - p[1], p_WC[i, 2] - p[2]
        v0, v1, v2 = v_WC[i, 0], v_WC[i, 1], v_WC[i, 2]
        r_sum[0] += r0
        r_sum[1] += r1
        r_sum[2] += r2
        rr = r0 * r0 + r1 * r1 + r2 * r2
        N[3, 3] += rr - r0 * r0
        N[4, 4] += rr - r1 * r1
        N[5, 5] += rr - r2 * r2
        N[3, 4] -= r0 * r1
        N[3, 5] -= r0 * r2
        N[4, 5] -= r1 * r2
        rhs[0] += v0
        rhs[1] += v1
        rhs[2] += v2
        rhs[3] += r1 * v2 - r2 * v1
        rhs[4] += r2 * v0 - r0 * v2
        rhs[5] += r0 * v1 - r1 * v0
    N[4, 3], N[5, 3], N[5, 4] = N[3, 4], N[3, 5], N[4, 5]
    x, y, z = r_sum[0], r_sum[1], r_sum[2]
    # ΣS = S(Σr) in the lower-left block, its negative (= its transpose) in the upper-right
    S = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    for a in range(3):
        N[a, a] = n
        for b in range(3):
            N[3 + a, b] = S[a][b]
            N[a, 3 + b] = -S[a][b]
    L, ok = compiled.cholesky_lower(N, compiled.CHOLESKY_PIVOT_RTOL)
    if not ok:
        return 1
    twist_out[:] = compiled.cho_solve(L, rhs)
    return 0


@njit
def _estimator_output_kernel(
    nodes_i, nodes_f, gravity_W, work, x, nq, bodies, p_BP, R_BF, p_WC, v_WC, R_WF,
    q_OC, c_OC, R_WO, p_WO, twist, quat, q_start, v_start, replace, out, est_pose, true_pose,
):  # fmt: skip
    """One estimator tick (forest points + :func:`rigid_grasp_estimate_kernel`) into outputs.

    ``out`` = x with (``replace``) the object's q (quaternion, position) and v ([ω; v]) from the
    estimate; ``est_pose`` / ``true_pose`` = [p; quaternion] of the estimate / of x. Returns
    the estimate kernel's status (1: collinear fingertip points, outputs not written).
    """
    forest_points_kernel(
        nodes_i, nodes_f, gravity_W, work, x[:nq], x[nq:], bodies, p_BP, R_BF, p_WC, v_WC, R_WF
    )
    if rigid_grasp_estimate_kernel(q_OC, c_OC, p_WC, v_WC, R_WO, p_WO, twist, quat):
        return 1
    out[:] = x
    for i in range(3):
        true_pose[i] = x[q_start + 4 + i]
        est_pose[i] = p_WO[i]
    for i in range(4):
        true_pose[3 + i] = x[q_start + i]
        est_pose[3 + i] = quat[i]
    if replace:
        for i in range(4):
            out[q_start + i] = quat[i]
        for i in range(3):
            out[q_start + 4 + i] = p_WO[i]
            out[v_start + i] = twist[3 + i]  # Drake's free-body velocities: [ω_WO; v_WO]
            out[v_start + 3 + i] = twist[i]
    return 0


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
        self._R_WO, self._p_WO, self._twist = np.zeros((3, 3)), np.zeros(3), np.zeros(6)
        self._quat = np.zeros(4)  # of R_WO (w, x, y, z)
        # The fingertip points and velocities by the kinematic forest (one numba call) when the
        # plant is one (revolute trees + free bodies), else by Drake's body poses/velocities.
        self._forest = self._forest_points = None
        try:
            self._forest = KinematicForest.from_plant(self._plant)
            self._forest_points = self._forest.points(self._frames, points)
        except UnsupportedForestError:
            self._forest = None
        b = len(self._frames)
        self._nq = self._plant.num_positions()
        self._p_WC, self._v_WC, self._R_WF = np.zeros((b, 3)), np.zeros((b, 3)), np.zeros((b, 3, 3))
        self._c_OC = self._p_OC.mean(axis=0)
        self._q_OC = self._p_OC - self._c_OC  # centered once (the fit's constant half)
        n = self._plant.num_positions() + self._plant.num_velocities()
        self._input = self.DeclareVectorInputPort("plant_state", n)
        self._cache = self.DeclareCacheEntry(
            "estimate",
            # calc looked up per call: a benchmark can time it (primo.analysis.bench.realtime)
            ValueProducer(
                allocate=lambda: AbstractValue.Make(object()),
                calc=lambda context, value: self._calc(context, value),
            ),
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
        if self._forest is not None:
            p_WC, v_WC, points = self._p_WC, self._v_WC, self._forest_points
            x = np.ascontiguousarray(x, dtype=float)
            forest_points_kernel(
                *self._forest.arrays, x[: self._nq], x[self._nq :], points.bodies,
                points.p_BP, points.R_BF, p_WC, v_WC, self._R_WF,
            )  # fmt: skip
        else:
            p_WC, v_WC = self._drake_points_and_velocities(x)
        R_WO, p_WO, twist = self._R_WO, self._p_WO, self._twist
        if rigid_grasp_estimate_kernel(
            self._q_OC, self._c_OC, p_WC, v_WC, R_WO, p_WO, twist, self._quat
        ):
            raise ContactError(
                f"system {self.get_name()!r}: the fingertip points are collinear (object pose "
                "not observable)"
            )
        return p_WO.copy(), R_WO.copy(), twist.copy()

    def _drake_points_and_velocities(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p_WC, v_WC) of the tracked points from Drake's body poses and velocities."""
        plant, context = self._plant, self._context
        plant.SetPositionsAndVelocities(context, x)
        X = self._poses()
        offset_W = (X[:, :, :3] @ self._offsets_B[:, :, None])[:, :, 0]  # R_WB p_BP
        p_WC = X[:, :, 3] + offset_W
        # Tracked point velocities v_P = v_B + ω_B × (R_WB p_BP), stacked (Drake: V = [ω; v]).
        V_WB = np.array(
            [plant.EvalBodySpatialVelocityInWorld(context, b).get_coeffs() for b in self._bodies]
        )
        S_w = (V_WB[:, :3] @ _LEVI_CIVITA).reshape(-1, 3, 3)  # S(ω_B)
        return p_WC, V_WB[:, 3:] + (S_w @ offset_W[:, :, None])[:, :, 0]

    def estimate_with_kernels(self, x: np.ndarray) -> np.ndarray:
        """The twist of :meth:`estimate` via the grasp-matrix kernels (for tests)."""
        p_WO, _, _ = self.estimate(x)
        self._plant.SetPositionsAndVelocities(self._context, x)
        p_WC = self._points()
        V = []
        for body, offset in zip(self._bodies, self._offsets):
            V_WB = self._plant.EvalBodySpatialVelocityInWorld(self._context, body)
            r = self._plant.EvalBodyPoseInWorld(self._context, body).rotation().multiply(offset)
            V.append(V_WB.translational() + np.cross(V_WB.rotational(), r))
        G_a = grasp_matrix([partial_grasp_matrix(p - p_WO, point=True) for p in p_WC])
        return estimate_object_twist(G_a, np.concatenate(V))

    def _calc(self, context, value):
        if self._forest is not None:  # one compiled call (tested equal to the path below)
            x = EvalFiniteVector(self, self._input, context)
            n = x.size
            out, est_pose, true_pose = np.empty(n), np.empty(7), np.empty(7)
            points = self._forest_points
            status = _estimator_output_kernel(
                *self._forest.arrays, np.ascontiguousarray(x, dtype=float), self._nq,
                points.bodies, points.p_BP, points.R_BF, self._p_WC, self._v_WC, self._R_WF,
                self._q_OC, self._c_OC, self._R_WO, self._p_WO, self._twist, self._quat,
                self._q_start, self._v_start, self._source == "estimated", out, est_pose,
                true_pose,
            )  # fmt: skip
            if status:
                raise ContactError(
                    f"system {self.get_name()!r}: the fingertip points are collinear (object "
                    "pose not observable)"
                )
            value.set_value((out, est_pose, true_pose))
            return
        x = EvalFiniteVector(self, self._input, context).copy()
        p_WO, R_WO, twist = self.estimate(x)
        quat = self._quat.copy()  # of R_WO (the estimate's)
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
