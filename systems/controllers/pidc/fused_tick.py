"""The fused float PIDC tick: a forest pose-task tick in ONE compiled call (eqs. 2.47–2.51, 5.7).

One job: the common float case of the PIDC tick — model terms from the kinematic forest, point
contacts, a free body's 6-D pose task (the torso of a floating base, sec. 5.5.2, or the grasped
object, sec. 5.4.2 / eqs. 5.16–5.17) and the heuristic contact forces — as one numba call,
:func:`fused_pidc_tick_kernel`, instead of the five stage calls and their Python glue of
:mod:`primo.systems.controllers.pidc.pipeline`. It copies no math: it calls the stages' own
kernels in the stages' order —
:func:`~primo.systems.dynamics.forest_kernels.forest_dynamics_kernel` (M, h, J, J̇v, poses),
:func:`~primo.systems.dynamics.forest_kernels.free_body_pose_kernel` (free-body poses),
:func:`~primo.systems.controllers.pidc.object_dynamics.free_body_terms_kernel` (the object's
block, eqs. 5.13–5.14), :func:`~primo.systems.controllers.pidc.kernels.point_rows_kernel` (the
rigid-grasp rows, eq. 2.36 with eqs. 5.11–5.12, and the centroid forces of sec. 5.4.1),
:func:`~primo.systems.controllers.pidc.kernels.pose_motion_kernel` (x̃, ẍ_cmd, the impedance
wrench of eq. 5.17, τ₀ of eq. 5.16) and
:func:`~primo.systems.controllers.pidc.projection_kernels.rotated_pidc_into` (eqs. 2.47–2.51
and 5.7, with the pose task's Jacobian as the selection it is) — so it equals the staged tick to
rounding (tested, 1e-10 relative).

The call takes its ~30 constant arguments, the forest's node tables and its own workspace and
scratch packed in one array (the plan), the per-input ones in a second and the state as a
read-only view of the port's value (:func:`fused_pidc_tick_packed`, 4 arguments: numba's
dispatch costs ≈ 0.1–0.2 µs per array argument); it writes one packed array
(:func:`fused_layout`) allocated by the caller (numba boxes a returned array in ≈ 0.4 µs) and
returns a status, read as views by :class:`FusedTick`. The result's parts are written in place
by the stage kernels (their ``*_into`` forms) and the intermediate arrays are views of the
plan's scratch: one allocation per tick, the result.

The inputs other than ``state`` (the references, the desired force magnitudes, the active mask
and the object model) are read by :meth:`PidcFusedTick._calc_fused_inputs`, a cache entry that
depends on those ports only: a tick at a new state with unchanged references reads them from
that cache (exact: Drake invalidates the entry whenever one of those ports changes).

The choice is made once, at construction (:meth:`PidcFusedTick._prepare_fused`, the reason in
``fused_tick_reason()``). A tick the kernel cannot finish — any non-finite input, a zero
quaternion, a negative force magnitude, a contact switched off, dependent contact rows, a
singular inertia, a missing object model, a non-finite τ — returns a nonzero status and the
controller runs the staged tick for it, which computes the same equations on its generic
branches or raises primo's error for the offending port (never a silent change of result).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import ValueProducer

from primo.systems.controllers.pidc.contact import GRAVITY_W
from primo.systems.controllers.pidc.kernels import point_rows_into, pose_motion_into
from primo.systems.controllers.pidc.object_dynamics import free_body_terms_kernel
from primo.systems.controllers.pidc.projection_kernels import rotated_pidc_into
from primo.systems.core.errors import PrimoError
from primo.systems.dynamics.forest_kernels import forest_dynamics_kernel, free_body_pose_kernel
from primo.systems.numerics.jit import njit

FUSED_TICK_OK = 0  # status of fused_pidc_tick_kernel; anything else: run the staged tick


def fused_layout(nv: int, nu: int, B: int) -> tuple:
    """Slices of the kernel's packed result [τ; u; λ; x̃; J_c; v; p_WC; p_WO] (sizes below).

    τ (nv), u (nu), λ (3B), x̃ (6), J_c (3B × nv, row-major), v (nv), p_WC (B × 3,
    row-major), p_WO (3). One array: numba boxes each returned array (≈ 0.4 µs apiece).
    """
    sizes = (nv, nu, 3 * B, 6, 3 * B * nv, nv, 3 * B, 3)
    starts = np.cumsum((0, *sizes))
    return tuple(slice(int(a), int(b)) for a, b in zip(starts[:-1], starts[1:]))


def scratch_size(nv: int, B: int) -> int:
    """Size of the fused kernel's scratch array (:func:`fused_pidc_tick_kernel`).

    [M (nv × nv); h (nv); τ₀ (nv); J̇_c v (3B); F_c (3B); X_WP (B × 3 × 4); X_WO (3 × 4);
    X_pose (3 × 4); ẍ_cmd (6); the wrench (6)].
    """
    return nv * nv + 2 * nv + 18 * B + 36


@njit
def fused_pidc_tick_kernel(
    nodes_i, nodes_f, gravity_W, work, bodies, p_BP, R_BF,
    nq, checked_q, object_q, pose_q, ov, use_object,
    x, mass, I_O, g_W,
    refs, R_ref, f, normals, offsets, grasp, centroid,
    sel, pose_J, gains, pd, params, posture_q, vi, qi, passive, actuated_v, index, scratch,
    packed,
):  # fmt: skip
    """One PIDC tick of a forest pose task (the module docstring; float, numba).

    Args:
        nodes_i: the forest's int node table (``KinematicForest.arrays``, as the three below).
        nodes_f: its float node table.
        gravity_W: its g_W (3) [m/s²].
        work: its scratch array.
        bodies: the contact points' forest nodes (``ForestPoints``; all B contacts active).
        p_BP: the points in their node frames (B × 3) [m].
        R_BF: the points' frame orientations in their node frames (B × 3 × 3).
        nq: the number of positions of the state x.
        checked_q: q starts of floating bases whose quaternion no other pose checks.
        object_q: q start of the free object's quaternion (−1: none).
        pose_q: that of the pose body when it is not the object (−1: the object).
        ov: the object's first velocity index.
        use_object: replace the object's block of M, h (eqs. 5.13–5.14) by mass and I_O.
        x: the state [q; v] (nq + nv).
        mass: the object's mass [kg].
        I_O: its rotational inertia about the CoM in the object frame (3 × 3) [kg·m²].
        g_W: the gravity of the object terms (3) [m/s²].
        refs: [p_ref; v_ref; a_ref] (9) [m, m/s, m/s²].
        R_ref: the reference rotation (3 × 3).
        f: desired force magnitudes (B) [N].
        normals: the unit normals (B × 3) the feet push along −n unless ``centroid``.
        offsets: p_FC per contact (B × 3; zero: the forest's points are the contacts).
        grasp: rigid-grasp rows (eq. 2.36).
        centroid: forces toward the contacts' centroid (sec. 5.4.1).
        sel: the pose body's velocity indices [v; ω] (6).
        pose_J: the same selection as a matrix (6 × nv).
        gains: the pose law's [K; D] (12).
        pd: PD law on the acceleration (else the impedance wrench of eq. 5.17).
        params: τ₀'s [δ, nullspace_bias, posture kp, posture kd] (``secondary_kernel``).
        posture_q: the posture (nq).
        vi: the posture's velocity indices.
        qi: its position indices.
        passive: passive coordinates (eq. 5.7).
        actuated_v: v index of each actuator.
        index: 0, 1, …, B − 1 (every contact active; int64).
        scratch: the intermediate arrays (:func:`scratch_size`; overwritten, read by no
            caller: the tick's outputs are all in ``packed``).
        packed: the result [τ; u = Bᵀτ; λ; x̃; J_c; v; p_WC; p_WO] (:func:`fused_layout`),
            written (completely only when the status is ``FUSED_TICK_OK``).

    Returns:
        status: ``FUSED_TICK_OK`` or the step that failed (1 state, 2 quaternion, 3 contact
        rows/forces, 4 references, 5 projection, 6 non-finite τ).
    """
    nv = x.size - nq
    B = bodies.size
    for value in x:  # (a loop: no temporary array)
        if not math.isfinite(value):
            return 1
    # The packed result (fused_layout), its parts written in place by the stage kernels, and
    # the intermediate arrays as views of the scratch array (no allocation).
    nu = actuated_v.size
    tau, u = packed[0:nv], packed[nv : nv + nu]
    o = nv + nu
    lam, error = packed[o : o + 3 * B], packed[o + 3 * B : o + 3 * B + 6]
    o += 3 * B + 6
    J_c = packed[o : o + 3 * B * nv].reshape(3 * B, nv)
    o += 3 * B * nv
    v, p_WC = packed[o : o + nv], packed[o + nv : o + nv + 3 * B].reshape(B, 3)
    p_WO = packed[o + nv + 3 * B : o + nv + 3 * B + 3]
    M = scratch[0 : nv * nv].reshape(nv, nv)
    o = nv * nv
    h, tau_0 = scratch[o : o + nv], scratch[o + nv : o + 2 * nv]
    o += 2 * nv
    Jdot_c_v, F_c = scratch[o : o + 3 * B], scratch[o + 3 * B : o + 6 * B]
    o += 6 * B
    X_WP = scratch[o : o + 12 * B].reshape(B, 3, 4)
    o += 12 * B
    X_WO, X_pose = scratch[o : o + 12].reshape(3, 4), scratch[o + 12 : o + 24].reshape(3, 4)
    a_cmd, wrench = scratch[o + 24 : o + 30], scratch[o + 30 : o + 36]
    M[:] = 0.0  # the forest writes its DoFs' entries only
    h[:] = 0.0
    X_WO[:] = 0.0
    X_pose[:] = 0.0
    for i in range(nv):
        v[i] = x[nq + i]
    q = x[:nq]
    forest_dynamics_kernel(
        nodes_i, nodes_f, gravity_W, work, q, v, bodies, p_BP, R_BF, M, h, J_c, Jdot_c_v, X_WP
    )
    for k in range(checked_q.size):
        if free_body_pose_kernel(q, checked_q[k], X_pose):
            return 2
    if object_q >= 0 and free_body_pose_kernel(q, object_q, X_WO):
        return 2
    if pose_q >= 0 and free_body_pose_kernel(q, pose_q, X_pose):
        return 2
    if use_object:
        free_body_terms_kernel(M, h, ov, mass, I_O, X_WO[:, :3], v[ov : ov + 3], g_W)
    for i in range(3):
        p_WO[i] = X_WO[i, 3]
    status = point_rows_into(
        J_c, Jdot_c_v, X_WP, offsets, index, p_WO, v, ov if grasp else 0, grasp, centroid, f,
        p_WC, F_c,
    )  # fmt: skip
    if status:
        return 3
    if not centroid:  # push along −n with the given unit normals (sec. 5.5.2)
        for k in range(B):
            for i in range(3):
                F_c[3 * k + i] = -(f[k] * normals[k, i])
    X = X_pose if pose_q >= 0 else X_WO
    finite = pose_motion_into(
        refs[0:3], refs[3:6], refs[6:9], R_ref, X, q, v, M, h, sel, gains, pd, params,
        posture_q, vi, qi, error, a_cmd, wrench, tau_0,
    )  # fmt: skip
    if not finite:
        return 4
    status = rotated_pidc_into(
        M, h, J_c, Jdot_c_v, F_c, False, h, pose_J, sel, a_cmd, wrench, not pd, tau_0,
        passive, tau, lam,
    )  # fmt: skip  (J = pose_J is the selection sel: JQ = Q[sel])
    if status:
        return 5
    for k in range(nu):
        u[k] = tau[actuated_v[k]]
        if not math.isfinite(u[k]):
            return 6
    return FUSED_TICK_OK


_HEADER = 17  # the int part's header (pack_fused_plan)


def pack_fused_plan(
    nq, checked_q, object_q, pose_q, ov, use_object, grasp, centroid, pd, sel, vi, qi, passive,
    actuated_v, gains, params, posture_q, normals, offsets, pose_J, bodies, p_BP, R_BF, gravity_W,
    nodes_i, nodes_f, work_width, nv,
) -> np.ndarray:  # fmt: skip
    """The constant arguments of :func:`fused_pidc_tick_kernel` as ONE float array (the plan).

    A numba call costs ≈ 0.1–0.2 µs per array argument (type dispatch and unboxing): the ~30
    constant arguments, the forest's node tables (copies: they are constant), a workspace of
    its own and the kernel's scratch travel in one array, as the DynGHC fused kernel's.
    plan = [#ints; #floats; ints (int64 bits); floats; work (#nodes × work_width); scratch
    (:func:`scratch_size`)] with ints = [nq, object_q, pose_q, ov, use_object, grasp, centroid,
    pd, #checked_q, #vi, #passive, #actuated_v, B, #nodes, nodes_i's width, nodes_f's width,
    work_width; checked_q; sel (6); vi; qi; passive; actuated_v; bodies (B); 0..B − 1;
    nodes_i], floats = [gains (12); params (4); posture_q (nq); normals (3B); offsets (3B);
    pose_J (6 nv); p_BP (3B); R_BF (9B); gravity_W (3); nodes_f] (matrices row-major; bodies,
    p_BP, R_BF, gravity_W, nodes_i, nodes_f: the forest's points, gravity and node tables).
    """
    nodes_i = np.ascontiguousarray(nodes_i, dtype=np.int64)
    nodes_f = np.ascontiguousarray(nodes_f, dtype=float)
    header = [nq, object_q, pose_q, ov, use_object, grasp, centroid, pd]
    header += [len(checked_q), len(vi), len(passive), len(actuated_v), len(bodies)]
    header += [nodes_i.shape[0], nodes_i.shape[1], nodes_f.shape[1], work_width]
    ints = np.concatenate(
        [np.array(header), checked_q, sel, vi, qi, passive, actuated_v, bodies]
        + [np.arange(len(bodies)), nodes_i.ravel()]
    ).astype(np.int64)
    floats = np.concatenate(
        [
            np.ravel(a)
            for a in (gains, params, posture_q, normals, offsets, pose_J, p_BP, R_BF, gravity_W)
        ]
        + [nodes_f.ravel()]
    ).astype(float)
    work = np.zeros(nodes_i.shape[0] * work_width + scratch_size(nv, len(bodies)))
    head = np.array([ints.size, floats.size], dtype=float)
    return np.concatenate([head, ints.view(np.float64), floats, work])


def pack_fused_inputs(mass, I_O, g_W, refs, R_ref, f) -> np.ndarray:
    """The per-input arguments of :func:`fused_pidc_tick_kernel` as one array.

    [mass; I_O (9, row-major); g_W (3); refs (9); R_ref (9, row-major); f (B)].
    """
    return np.concatenate([[mass], np.ravel(I_O), g_W, refs, np.ravel(R_ref), f]).astype(float)


@njit
def fused_pidc_tick_packed(plan, x, inputs, packed):
    """:func:`fused_pidc_tick_kernel` with packed arguments (4 instead of 37; numba).

    ``plan``: :func:`pack_fused_plan` (its workspace and scratch overwritten); ``inputs``:
    :func:`pack_fused_inputs`; x read only (a view of the port may be passed); ``packed``: a
    new array of :func:`fused_layout`'s size, the result (allocated by the caller: numba boxes
    a returned array in ≈ 0.4 µs, an int for free). Returns the status.
    """
    n_ints, n_floats = int(plan[0]), int(plan[1])
    ints = plan[2 : 2 + n_ints].view(np.int64)
    floats = plan[2 + n_ints : 2 + n_ints + n_floats]
    nq, B = ints[0], ints[12]
    nv = x.size - nq
    n_checked, n_post, n_passive, nu = ints[8], ints[9], ints[10], ints[11]
    n_nodes, width_i, width_f, width_work = ints[13], ints[14], ints[15], ints[16]
    i = _HEADER
    checked_q = ints[i : i + n_checked]
    i += n_checked
    sel = ints[i : i + 6]
    i += 6
    vi = ints[i : i + n_post]
    qi = ints[i + n_post : i + 2 * n_post]
    i += 2 * n_post
    passive = ints[i : i + n_passive]
    actuated_v = ints[i + n_passive : i + n_passive + nu]
    i += n_passive + nu
    bodies, index = ints[i : i + B], ints[i + B : i + 2 * B]
    i += 2 * B
    nodes_i = ints[i : i + n_nodes * width_i].reshape(n_nodes, width_i)
    gains, params, posture_q = floats[0:12], floats[12:16], floats[16 : 16 + nq]
    j = 16 + nq
    normals = floats[j : j + 3 * B].reshape(B, 3)
    offsets = floats[j + 3 * B : j + 6 * B].reshape(B, 3)
    pose_J = floats[j + 6 * B : j + 6 * B + 6 * nv].reshape(6, nv)
    j += 6 * B + 6 * nv
    p_BP = floats[j : j + 3 * B].reshape(B, 3)
    R_BF = floats[j + 3 * B : j + 12 * B].reshape(B, 3, 3)
    gravity_W = floats[j + 12 * B : j + 12 * B + 3]
    j += 12 * B + 3
    nodes_f = floats[j : j + n_nodes * width_f].reshape(n_nodes, width_f)
    o = 2 + n_ints + n_floats
    work = plan[o : o + n_nodes * width_work].reshape(n_nodes, width_work)
    scratch = plan[o + n_nodes * width_work :]
    I_O = inputs[1:10].reshape(3, 3)
    R_ref = inputs[22:31].reshape(3, 3)
    return fused_pidc_tick_kernel(
        nodes_i, nodes_f, gravity_W, work, bodies, p_BP, R_BF,
        nq, checked_q, ints[1], ints[2], ints[3], ints[4] != 0,
        x, inputs[0], I_O, inputs[10:13],
        inputs[13:22], R_ref, inputs[31 : 31 + B], normals, offsets, ints[5] != 0, ints[6] != 0,
        sel, pose_J, gains, ints[7] != 0, params, posture_q, vi, qi, passive, actuated_v, index,
        scratch, packed,
    )  # fmt: skip


def _view(part: int, doc: str, *, matrix: bool = False, points: bool = False, flag=None):
    """A read-only attribute: part ``part`` of the packed result of a fused tick.

    Shaped as J_c (``matrix``) or B × 3 (``points``); None when ``flag`` (an index into the
    static data) is False.
    """

    def get(tick):
        static = tick._static
        if flag is not None and not static[flag]:
            return None
        view = tick._packed[static[0][part]]
        if matrix:
            return view.reshape(static[1])
        return view.reshape(-1, 3) if points else view

    return property(get, doc=doc)


class FusedTick:
    """A fused tick's result with PidcTick's attributes, read from one array.

    The attributes are views of the kernel's packed result, made when read (the torque reads
    only ``u``). ``active``, ``slices``, ``kinds``, ``normals`` as the staged tick gives them
    (every contact active); ``p_WC`` None unless the constraint or the forces need the
    positions, ``p_WO`` None without an object.
    """

    __slots__ = ("_packed", "_static", "active", "u")
    projection = "fused_kernel"

    def __init__(self, packed, static, active):
        self._packed, self._static, self.active = packed, static, active
        self.u = packed[static[0][1]]  # actuation u = Bᵀτ (nu) [N·m]: every tick reads it

    tau = _view(0, "generalized forces τ (nv) [N·m]")
    lam = _view(2, "predicted constraint force λ (3B) [N]")
    task_error = _view(3, "pose task error x̃ (6)")
    J_c = _view(4, "constraint Jacobian (3B × nv)", matrix=True)
    v = _view(5, "velocities (nv)")
    p_WC = _view(6, "contact points (B × 3) [m] or None", points=True, flag=5)
    p_WO = _view(7, "object CoM (3) [m] or None", flag=6)
    slices = property(lambda tick: tick._static[2], doc="rows of J_c per contact")
    kinds = property(lambda tick: tick._static[3], doc="contact kinds")
    normals = property(lambda tick: tick._static[4], doc="unit normals (B × 3) or None")


class FusedInputs:
    """The non-state inputs of a fused tick (the value of the ``pidc_fused_inputs`` cache entry).

    Attributes:
        usable: every input is finite and valid, every contact active and the object model
            given (if any); otherwise the staged tick runs (and raises for a bad port).
        packed: the object model, gravity, references, R_ref and force magnitudes
            (:func:`pack_fused_inputs`).
        active: the active mask (the staged tick's).
    """

    __slots__ = ("usable", "packed", "active")

    def __init__(self, usable, packed, active):
        self.usable, self.packed, self.active = usable, packed, active


_UNUSABLE = FusedInputs(False, None, None)  # inputs the staged tick must handle


class PidcFusedTick:
    """The fused tick of the PIDC controller (mixin of its LeafSystem; module docstring)."""

    def _prepare_fused(self, config) -> str:
        """Chooses the fused tick once (``self._fused_args`` or None); returns the reason."""
        self._fused_args = None
        provider = self._provider
        if provider.name != "forest":
            return f"staged: the model terms are not the forest's ({provider.reason})"
        if config.motion != "object" or self._pose_sel is None:
            return "staged: the fused tick covers the pose task of a free body only"
        if config.force_direction != "centroid" and self._unit_normals is None:
            return "staged: radial contact normals (the fused tick takes given normals)"
        forest, points = provider._forest, provider._points
        use_object = provider._object_q >= 0
        pose_q = -1 if self._pose_is_object else provider._pose_q
        if pose_q < 0 and not self._pose_is_object:
            return "staged: the pose body's pose is not the forest's"
        selection = np.zeros_like(self._pose_J)
        selection[np.arange(6), self._pose_sel] = 1.0
        if not np.array_equal(self._pose_J, selection):  # the kernel uses J Q = Q[sel]
            return "staged: the pose task's Jacobian is not the selection of its velocities"
        B = self.num_contacts
        normals = self._unit_normals if self._unit_normals is not None else np.zeros((B, 3))
        params, posture_q, vi, qi = self._secondary_args
        plan = pack_fused_plan(
            self.nq, provider._unchecked_q, provider._object_q, pose_q,
            self._object_v if self._object_v is not None else 0, use_object,
            config.constraint == "rigid_grasp", config.force_direction == "centroid",
            config.law == "pd", self._pose_sel, vi, qi, self._passive, self._actuated_v,
            self._gains, params, posture_q, normals, provider._zero_offsets, self._pose_J,
            points.bodies, points.p_BP, points.R_BF, forest.arrays[2], forest.nodes_i,
            forest.nodes_f, forest.work.shape[1], self.nv,
        )  # fmt: skip
        # One plan per controller: its workspace and scratch are overwritten by every tick, as
        # the forest's ``work`` (the outputs are a new array per tick: cached ticks never share
        # memory).
        self._fused_args = (plan,)
        self._fused_plan = plan
        # What every fused tick hands the diagnostics, as the staged tick does (all active).
        nu = int(np.asarray(self._actuated_v).size)
        layout = fused_layout(self.nv, nu, B)
        self._fused_size = layout[-1].stop  # the packed result's size
        self._fused_static = (
            layout, (3 * B, self.nv), self._point_slices[:B],
            self._point_kinds[:B],
            None if config.force_direction == "centroid" else self._unit_normals,
            self._need_positions, self._object_v is not None,
        )  # fmt: skip
        ports = [*self._reference_list, self._force_desired, self._active]
        if self._object_model is not None:
            ports.append(self._object_model)
        self._fused_inputs = self.DeclareCacheEntry(
            "pidc_fused_inputs",
            ValueProducer(  # calc looked up per call: primo.analysis.bench.realtime times it
                allocate=lambda: AbstractValue.Make(object()),
                calc=lambda context, value: self._calc_fused_inputs(context, value),
            ),
            prerequisites_of_calc={self.input_port_ticket(p.get_index()) for p in ports},
        )
        return (
            "fused: forest model terms, point contacts and a free body's pose task in one "
            "compiled call (the staged tick for the ticks it cannot finish)"
        )

    def _calc_fused_inputs(self, context, abstract_value) -> None:
        """FusedInputs of the reference, force, active and object-model ports (no raising).

        Computed again whenever one of those ports changes (every step of a closed loop with
        moving references), so it writes the packed array of :func:`pack_fused_inputs` in
        place, with one finiteness test, and the rotation of the staged tick's cache.
        """
        ports = self._reference_list
        packed = np.empty(31 + self.num_contacts)
        try:
            for k in range(3):  # p_ref, v_ref, a_ref
                packed[13 + 3 * k : 16 + 3 * k] = ports[k].EvalBasicVector(context).value()
            packed[31:] = self._force_desired.EvalBasicVector(context).value()
            quat = ports[3].EvalBasicVector(context).value()
            active = self._active_mask(context)
            finite = math.isfinite(packed[13:22].sum() + packed[31:].sum() + quat.sum())
            if not (finite and active.all()):
                abstract_value.set_value(_UNUSABLE)
                return
            packed[22:31] = self._rotation_reference(quat, context).reshape(-1)  # row-major
            packed[10:13] = GRAVITY_W
            if self._object_model is None:
                packed[0:10] = 0.0
            elif not self._object_model.HasValue(context):
                abstract_value.set_value(_UNUSABLE)  # the forest's Drake delegate
                return
            else:
                model = self._object_model_fast(context)
                packed[0] = model.mass
                packed[1:10] = np.asarray(model.inertia_O, dtype=float).reshape(-1)
        except PrimoError:  # the staged tick raises it, in its order of the ports
            abstract_value.set_value(_UNUSABLE)
            return
        abstract_value.set_value(FusedInputs(True, packed, active))

    def _fused_tick(self, context) -> FusedTick | None:
        """The tick by :func:`fused_pidc_tick_packed`, or None (run the staged tick)."""
        inputs = self._fused_inputs.Eval(context)
        if not inputs.usable:
            return None
        x = self._state.EvalBasicVector(context).get_value()  # read only, not copied
        packed = np.empty(self._fused_size)  # new per tick: cached ticks share no memory
        if fused_pidc_tick_packed(self._fused_plan, x, inputs.packed, packed):
            return None  # a status other than FUSED_TICK_OK
        return FusedTick(packed, self._fused_static, inputs.active)


__all__ = [
    "FUSED_TICK_OK",
    "FusedInputs",
    "FusedTick",
    "PidcFusedTick",
    "fused_layout",
    "fused_pidc_tick_kernel",
    "fused_pidc_tick_packed",
    "pack_fused_inputs",
    "pack_fused_plan",
    "scratch_size",
]
