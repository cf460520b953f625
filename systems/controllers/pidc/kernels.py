"""numba kernels of the PIDC tick's float stages (contact rows, diagnostics, τ₀, pose task).

Each kernel is the float implementation of ONE stage of
:mod:`primo.systems.controllers.pidc.pipeline` (whose scalar-generic implementation gives the
same numbers to rounding, tested): :func:`point_rows_kernel` (rigid-grasp rows J_c = J_a −
G_aᵀJ_O, eq. 2.36 with eqs. 5.11–5.12, and the centroid forces of sec. 5.4.1),
:func:`point_diagnostics_kernel` (friction-cone margins, constraint speeds),
:func:`secondary_kernel` (τ₀ of eq. 5.16) and :func:`pose_motion_kernel` (the pose task of
sec. 5.4.2 / eq. 5.17). :func:`point_rows_into`, :func:`secondary_into` and
:func:`pose_motion_into` are the same stages writing into given arrays (the fused tick's
scratch, :mod:`primo.systems.controllers.pidc.fused_tick`); the returning kernels call them
(one copy of the math). Compiled once and cached on disk (:mod:`primo.systems.numerics.jit`).
"""

from __future__ import annotations

import math

import numpy as np

from primo.systems.controllers.pidc.contact_forces import cone_margin
from primo.systems.controllers.pidc.object_dynamics import rotation_vector_kernel
from primo.systems.numerics.jit import njit


@njit
def point_rows_kernel(J_c, Jdot_c_v, X, offsets, index, p_WO, v, ov, grasp, centroid, f):
    """:func:`point_rows_into` with new arrays: returns (status, p_WC (b × 3), F_c (3b)).

    status 1: a contact coincides with the centroid, 2: a magnitude is negative or not finite
    (the caller raises for the port).
    """
    b = index.size
    p_WC = np.empty((b, 3))
    F_c = np.empty(3 * b)
    status = point_rows_into(
        J_c, Jdot_c_v, X, offsets, index, p_WO, v, ov, grasp, centroid, f, p_WC, F_c
    )
    return status, p_WC, F_c


@njit
def point_rows_into(J_c, Jdot_c_v, X, offsets, index, p_WO, v, ov, grasp, centroid, f, p_WC, F_c):
    """Point contacts: p_WC, the rigid-grasp rows (in place) and centroid forces (float).

    The active contacts are ``index`` (b) into the per-contact ``offsets`` p_FC (B × 3) and
    magnitudes f (B). p_WC = p_WF + R_WF p_FC from the frame poses X (b × 3 × 4; empty: not
    needed). Rigid grasp
    (J_c_rows = J_a − G_aᵀJ_O with the free body's selection J_O, as ``_constraint``): the rows
    of contact k get + S(r) on ω_O and − I on v_O, r = p_C − p_O, and J̇_c q̇ gains ṙ × ω_O
    written as ṙ S(ω_O), ṙ = v_C − v_O (the free body's J̇_O q̇ = 0). ``centroid``: F_c of
    :func:`primo.systems.controllers.pidc.contact_forces.centroid_contact_forces` with magnitudes f
    (sec. 5.4.1).

    p_WC (b × 3) and F_c (3b) are written (zeros first: rows of X not given stay 0, F_c is 0
    unless ``centroid``).

    Returns:
        status: 0; 1: a contact coincides with the centroid, 2: a magnitude is negative or
        not finite (the caller raises for the port).
    """
    b = index.size
    p_WC[:] = 0.0
    F_c[:] = 0.0
    for value in f:  # (a loop: no temporary array)
        if not math.isfinite(value):
            return 2
    for k in range(b):
        if f[index[k]] < 0.0:
            return 2
    for k in range(X.shape[0]):
        o = offsets[index[k]]
        for i in range(3):
            p_WC[k, i] = X[k, i, 3] + (X[k, i, 0] * o[0] + X[k, i, 1] * o[1] + X[k, i, 2] * o[2])
    if grasp:
        J_v = np.zeros(3 * b)  # contact point velocities v_C (before the object columns change)
        for row in range(3 * b):
            for j in range(v.size):
                J_v[row] += J_c[row, j] * v[j]
        w0, w1, w2 = v[ov], v[ov + 1], v[ov + 2]
        for k in range(b):
            row = 3 * k
            r0, r1, r2 = p_WC[k, 0] - p_WO[0], p_WC[k, 1] - p_WO[1], p_WC[k, 2] - p_WO[2]
            J_c[row, ov + 1] += -r2  # + S(r) J_Oω
            J_c[row, ov + 2] += r1
            J_c[row + 1, ov] += r2
            J_c[row + 1, ov + 2] += -r0
            J_c[row + 2, ov] += -r1
            J_c[row + 2, ov + 1] += r0
            for i in range(3):
                J_c[row + i, ov + 3 + i] -= 1.0  # − J_Ov
            d0 = J_v[row] - v[ov + 3]  # ṙ = v_C − v_O
            d1 = J_v[row + 1] - v[ov + 4]
            d2 = J_v[row + 2] - v[ov + 5]
            Jdot_c_v[row] += d1 * w2 - d2 * w1
            Jdot_c_v[row + 1] += -d0 * w2 + d2 * w0
            Jdot_c_v[row + 2] += d0 * w1 - d1 * w0
    if centroid:
        center = np.zeros(3)
        for k in range(b):
            center += p_WC[k]
        center = center / b
        for k in range(b):
            d = center - p_WC[k]
            length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            if length < 1e-9:
                return 1
            F_c[3 * k : 3 * k + 3] = f[index[k]] * d / length
    return 0


@njit
def point_diagnostics_kernel(lam, normals, mu, J_c, v, indices, forces, margin, speed):
    """Per active point contact: predicted force, friction margin, constraint speed (float).

    The diagnostics of :meth:`_calc_diagnostics` for point contacts in one compiled loop:
    forces[i] = λ_k (world) [N]; the margin of
    :func:`primo.systems.controllers.pidc.contact_forces.friction_cone_margins`,
    μ f_n − ‖f_t‖ with f_n = −n·F (n the unit outward normal); speed[i] = ‖(J_c q̇)_k‖ [m/s].
    ``lam`` may be empty (no prediction: forces and margins stay 0). Returns (violation:
    some contact outside its cone or not pushing, status: 1 for a zero/non-finite normal or a
    non-finite force, else 0).
    """
    violation = False
    nv = v.size
    for k in range(indices.size):
        i = indices[k]
        s = 0.0
        for r in range(3):
            rate = 0.0
            for j in range(nv):
                rate += J_c[3 * k + r, j] * v[j]
            s += rate * rate
        speed[i] = math.sqrt(s)
        if lam.size == 0:
            continue
        n0, n1, n2 = normals[k, 0], normals[k, 1], normals[k, 2]
        length = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if not (length >= 1e-12 and math.isfinite(length)):
            return violation, 1
        n0, n1, n2 = n0 / length, n1 / length, n2 / length
        f0, f1, f2 = lam[3 * k], lam[3 * k + 1], lam[3 * k + 2]
        if not math.isfinite(f0 + f1 + f2):
            return violation, 1
        forces[i, 0], forces[i, 1], forces[i, 2] = f0, f1, f2
        normal, _, margin[i] = cone_margin(f0, f1, f2, n0, n1, n2, mu)
        if not (margin[i] >= 0.0 and normal > 0.0):
            violation = True
    return violation, 0


@njit
def secondary_kernel(q, v, M, h, params, posture_q, vi, qi):
    """τ₀ of :func:`secondary_into` as a new array (nv)."""
    tau_0 = np.empty(v.size)
    secondary_into(q, v, M, h, params, posture_q, vi, qi, tau_0)
    return tau_0


@njit
def secondary_into(q, v, M, h, params, posture_q, vi, qi, tau_0):
    """τ₀ = h + M a_post − δ q̇ into ``tau_0`` (float; ``params`` = [δ, bias, kp, kd]).

    τ₀ of eq. 5.16 (``params`` = [δ, nullspace_bias, posture kp, posture kd]). The posture PD
    a_post = kp (q_post − q) − kd q̇ acts on the velocity indices vi (position indices qi),
    zero elsewhere.
    """
    delta, bias = params[0], params[1] != 0.0
    n = v.size
    tau_0[:] = 0.0
    for i in range(n):
        if delta:
            tau_0[i] = h[i] - delta * v[i] if bias else -delta * v[i]
        elif bias:
            tau_0[i] = h[i]
    for k in range(vi.size):  # + M a_post
        j = vi[k]
        a = params[2] * (posture_q[qi[k]] - q[qi[k]]) - params[3] * v[j]
        for i in range(n):
            tau_0[i] += M[i, j] * a


@njit
def pose_motion_kernel(
    p_ref, v_ref, a_ref, R_ref, X, q, v, M, h, sel, gains, pd, params, posture_q, vi, qi
):
    """(finite, ẍ_cmd, wrench, x̃, τ₀) of :func:`pose_motion_into` as new arrays (float).

    ``wrench`` is empty for the PD law (its feedback is in ẍ_cmd).
    """
    error, a_cmd, feedback, tau_0 = np.empty(6), np.empty(6), np.empty(6), np.empty(v.size)
    finite = pose_motion_into(
        p_ref, v_ref, a_ref, R_ref, X, q, v, M, h, sel, gains, pd, params, posture_q, vi, qi,
        error, a_cmd, feedback, tau_0,
    )  # fmt: skip
    if pd:
        return finite, a_cmd, np.zeros(0), error, tau_0
    return finite, a_cmd, feedback, error, tau_0


@njit
def pose_motion_into(
    p_ref, v_ref, a_ref, R_ref, X, q, v, M, h, sel, gains, pd, params, posture_q, vi, qi,
    error, a_cmd, feedback, tau_0,
):  # fmt: skip
    """x̃, ẍ_cmd, the feedback and τ₀ of a free body's pose task into the last four (float).

    The pose task of sec. 5.4.2, eq. 5.17: x̃ = [p_ref − p; log(R_ref Rᵀ)] (X = [R | p]),
    x̃̇ = [v_ref; 0] − [v; ω] (the selection ``sel`` of q̇), the feedback K x̃ + D x̃̇
    (``gains`` = [K; D], 12) is added to ẍ_cmd = [a_ref; 0] (``pd``) or is the impedance
    wrench (else; ``feedback`` is written either way); τ₀ of :func:`secondary_into` (params,
    posture_q, vi, qi). Returns False when a reference is not finite (the caller then raises
    for the port).
    """
    finite = True  # (loops: no temporary arrays)
    for value in p_ref:
        finite = finite and math.isfinite(value)
    for value in v_ref:
        finite = finite and math.isfinite(value)
    for value in a_ref:
        finite = finite and math.isfinite(value)
    R_err = np.zeros((3, 3))  # R_ref Rᵀ
    for i in range(3):
        for j in range(3):
            for k in range(3):
                R_err[i, j] += R_ref[i, k] * X[j, k]
    error[3:] = rotation_vector_kernel(R_err)
    a_cmd[:] = 0.0
    for i in range(6):
        error_dot = -v[sel[i]]
        if i < 3:
            error[i] = p_ref[i] - X[i, 3]
            error_dot += v_ref[i]
            a_cmd[i] = a_ref[i]
        feedback[i] = gains[i] * error[i] + gains[6 + i] * error_dot
    secondary_into(q, v, M, h, params, posture_q, vi, qi, tau_0)
    if pd:
        for i in range(6):
            a_cmd[i] = a_cmd[i] + feedback[i]
    return finite
