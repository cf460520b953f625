"""The compiled float kernels of the PIDC fast tick (controllers/pidc: contact, controller).

The fused kernel :func:`primo.systems.controllers.pidc.projection_kernels.rotated_pidc_kernel`
against the numpy/LAPACK kernels
(:class:`FullRankConstraintBasis`, :func:`pidc_torque_from_basis`), its status codes, and the
fast tick against the generic tick for the motion modes and the bad-input errors.
"""

import numpy as np
import pytest
from conftest import anymal_feet_pidc_config, hand_pidc_inputs
from scipy.linalg import lapack

from primo import models
from primo.systems.controllers.pidc.config import Contact, PidcConfig
from primo.systems.controllers.pidc.contact import ContactError
from primo.systems.controllers.pidc.contact_nullspace import FullRankConstraintBasis
from primo.systems.controllers.pidc.controller import ProjectedInverseDynamicsController
from primo.systems.controllers.pidc.pidc_projection import pidc_torque_from_basis
from primo.systems.controllers.pidc.projection_kernels import (
    FUSED_COUPLING,
    FUSED_DEPENDENT,
    FUSED_INERTIA,
    FUSED_NONFINITE,
    FUSED_OK,
    FUSED_TASK,
    rotated_pidc_kernel,
)
from primo.systems.core.errors import ConfigError, NonFiniteInputError
from primo.systems.numerics.compiled import householder_q as _householder_q
from primo.systems.numerics.compiled import householder_rows as _householder_rows

TIPS = tuple(f"arm{i}.fingertip" for i in range(4))
D, M_ROWS, K_TASK = 34, 12, 6
PASSIVE = np.arange(28, 34)


@pytest.fixture(scope="module")
def hand():
    """The lwr_hand model (four arms, a free object)."""
    return models.load("lwr_hand")


def _problem(seed):
    """A random full-row-rank J_c, SPD M (Drake's column-major layout) and task data."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(D, D))
    return dict(
        M=np.asfortranarray(A @ A.T + np.eye(D)),
        h=rng.normal(size=D),
        J_c=rng.normal(size=(M_ROWS, D)),
        Jdot_c_v=rng.normal(size=M_ROWS),
        F_c=rng.normal(size=M_ROWS),
        J=rng.normal(size=(K_TASK, D)),
        rhs=rng.normal(size=K_TASK),
        wrench=rng.normal(size=K_TASK),
        tau_0=rng.normal(size=D),
        tau_u=rng.normal(size=D),
    )


def _kernel(p, *, joint=False, use_wrench=True, passive=PASSIVE):
    return rotated_pidc_kernel(
        p["M"], p["h"], p["J_c"], p["Jdot_c_v"], p["F_c"], joint, p["tau_u"], p["J"],
        p["rhs"], p["wrench"], use_wrench, p["tau_0"], passive,
    )  # fmt: skip


def _reference(p, *, joint=False, use_wrench=True, passive=PASSIVE):
    """The same tick with the numpy/LAPACK kernels (the former float fast path)."""
    M, h, J = p["M"], p["h"], p["J"]
    basis = FullRankConstraintBasis(p["J_c"])
    basis.set_inertia(M)
    m, Q, Mt = basis.m, basis.Q, basis.Mt
    h_t = Q.T @ h
    y1 = basis.solve_R(p["Jdot_c_v"], trans=True)
    qdd0_t = np.r_[-y1, -basis.solve_reduced(h_t[m:] - Mt[m:, :m] @ y1)]
    if joint:
        tau_u = p["tau_u"]
    else:
        JQ = J @ Q
        P = JQ[:, m:]
        Z = lapack.dtrtrs(basis.L, P.T, lower=1)[0]
        L_task = np.linalg.cholesky(Z.T @ Z)
        F = np.linalg.solve(L_task @ L_task.T, p["rhs"] - JQ @ qdd0_t)
        if use_wrench:
            F = F + p["wrench"]
        tau_0_t = Q.T @ p["tau_0"]
        g = F - np.linalg.solve(L_task @ L_task.T, P @ basis.solve_reduced(tau_0_t[m:]))
        tau_u = p["tau_0"] + J.T @ g
    tau_u_t = Q.T @ tau_u
    qdd_t = qdd0_t.copy()
    qdd_t[m:] += basis.solve_reduced(tau_u_t[m:])
    eps_1 = Mt[:m] @ qdd_t
    c = basis.R_times(p["F_c"]) + h_t[:m] + eps_1
    tau, coefficient = pidc_torque_from_basis(basis.Q1, passive, tau_u_t[:m] - c, tau_u)
    lam = basis.solve_R(tau_u_t[:m] - coefficient - h_t[:m] - eps_1)
    return tau, lam


def test_householder_matches_lapack():
    """The compiled Householder QR and its compact-WY Q equal LAPACK dgeqrf/dorgqr (1e-13)."""
    J_c = np.random.default_rng(0).normal(size=(M_ROWS, D))
    A, taus = J_c.copy(), np.empty(M_ROWS)
    _householder_rows(A, taus)
    qr_, tau_ref, _, _ = lapack.dgeqrf(J_c.T)
    np.testing.assert_allclose(np.triu(A.T[:M_ROWS]), np.triu(qr_[:M_ROWS]), atol=1e-13)
    np.testing.assert_allclose(taus, tau_ref, atol=1e-13)
    full = np.zeros((D, D), order="F")
    full[:, :M_ROWS] = qr_
    Q_ref = lapack.dorgqr(full, tau_ref)[0]
    Q = _householder_q(A, taus, D)
    np.testing.assert_allclose(Q, Q_ref, atol=1e-13)
    np.testing.assert_allclose(Q.T @ Q, np.eye(D), atol=1e-13)


@pytest.mark.parametrize(
    "options",
    [
        dict(),
        dict(use_wrench=False),
        dict(joint=True),
        dict(passive=np.zeros(0, dtype=np.int64)),
    ],
)
def test_rotated_kernel_matches_numpy_kernels(options):
    """rotated_pidc_kernel gives the τ, λ of the numpy/LAPACK kernels (1e-11 relative)."""
    p = _problem(1)
    status, tau, lam = _kernel(p, **options)
    assert status == FUSED_OK
    tau_ref, lam_ref = _reference(p, **options)
    np.testing.assert_allclose(tau, tau_ref, rtol=0, atol=1e-11 * np.abs(tau_ref).max())
    np.testing.assert_allclose(lam, lam_ref, rtol=0, atol=1e-11 * np.abs(lam_ref).max())
    passive = options.get("passive", PASSIVE)
    np.testing.assert_allclose(tau[passive], 0.0, atol=1e-10 * np.abs(tau).max())  # (I − S)τ = 0


@pytest.mark.parametrize("use_wrench", [True, False])
def test_rotated_into_with_a_selection_equals_the_dense_selection_matrix(use_wrench):
    """rotated_pidc_into with ``sel`` (J Q = Q[sel]) = the dense J and the numpy kernels.

    A pose task's J selects 6 velocities: the selection path must give the dense product's
    τ, λ (1e-13 relative: only the rounding of the skipped zeros may differ) and the
    numpy/LAPACK reference (1e-11), and write nothing else on a failing status.
    """
    from primo.systems.controllers.pidc.projection_kernels import rotated_pidc_into

    p = _problem(5)
    sel = np.r_[30:33, 27:30].astype(np.int64)  # [v; ω] of a body, as the controller packs it
    J = np.zeros((K_TASK, D))
    J[np.arange(K_TASK), sel] = 1.0
    p = dict(p, J=J)
    tau, lam = np.full(D, np.nan), np.full(M_ROWS, np.nan)
    status = rotated_pidc_into(
        p["M"], p["h"], p["J_c"], p["Jdot_c_v"], p["F_c"], False, p["tau_u"], np.zeros((1, 1)),
        sel, p["rhs"], p["wrench"], use_wrench, p["tau_0"], PASSIVE, tau, lam,
    )  # fmt: skip
    assert status == FUSED_OK
    status, tau_dense, lam_dense = _kernel(p, use_wrench=use_wrench)
    assert status == FUSED_OK
    np.testing.assert_allclose(tau, tau_dense, rtol=0, atol=1e-13 * np.abs(tau_dense).max())
    np.testing.assert_allclose(lam, lam_dense, rtol=0, atol=1e-13 * np.abs(lam_dense).max())
    tau_ref, lam_ref = _reference(p, use_wrench=use_wrench)
    np.testing.assert_allclose(tau, tau_ref, rtol=0, atol=1e-11 * np.abs(tau_ref).max())
    np.testing.assert_allclose(lam, lam_ref, rtol=0, atol=1e-11 * np.abs(lam_ref).max())


def test_in_place_solves_equal_the_copying_solves():
    """solve_lower_columns_into, solve_lower_t_into, cho_solve_into = their copying versions.

    The same loops in the same order: equal to the last bit (seeded SPD factors, 6 × 6).
    """
    from primo.systems.numerics import compiled

    rng = np.random.default_rng(6)
    A = rng.normal(size=(6, 6))
    L, ok = compiled.cholesky_lower(A @ A.T + np.eye(6), 0.0)
    assert ok
    X, b = rng.normal(size=(6, 4)), rng.normal(size=6)
    X_in, b_t, b_c = X.copy(), b.copy(), b.copy()
    compiled.solve_lower_columns_into(L, X_in)
    compiled.solve_lower_t_into(L, b_t)
    compiled.cho_solve_into(L, b_c)
    np.testing.assert_array_equal(X_in, compiled.solve_lower_columns(L, X))
    np.testing.assert_array_equal(b_t, compiled.solve_lower_t(L, b))
    np.testing.assert_array_equal(b_c, compiled.cho_solve(L, b))
    np.testing.assert_allclose((L @ L.T) @ b_c, b, atol=1e-12)  # an independent check


def test_rotated_kernel_status_codes():
    """Dependent rows, NaN, a singular K or Λ_c and rank(B) < n_u give their status codes."""
    p = _problem(2)
    dependent = dict(p, J_c=np.vstack([p["J_c"][:-1], p["J_c"][:1]]))
    assert _kernel(dependent)[0] == FUSED_DEPENDENT
    bad = p["J_c"].copy()
    bad[3, 5] = np.nan
    assert _kernel(dict(p, J_c=bad))[0] == FUSED_NONFINITE
    assert _kernel(dict(p, M=np.asfortranarray(np.zeros((D, D)))))[0] == FUSED_INERTIA
    assert _kernel(dict(p, J=np.zeros((K_TASK, D))))[0] == FUSED_TASK  # J W_c Jᵀ = 0
    assert _kernel(p, passive=np.arange(D - M_ROWS - 1, D))[0] == FUSED_COUPLING  # n_u > m
    coupled = np.zeros((M_ROWS, D))  # the constraint never touches coordinate 33
    coupled[:, :33] = p["J_c"][:, :33]
    assert _kernel(dict(p, J_c=coupled), passive=np.array([32, 33]))[0] == FUSED_COUPLING


def _fix(system, context, values):
    for name, value in values.items():
        system.GetInputPort(name).FixValue(context, np.atleast_1d(np.asarray(value, float)))


def _fast_tick(controller, context):
    """The tick with the controller's own (compiled, float) model-term provider."""
    assert controller._provider.compiled, controller.model_terms_reason()
    return controller._run_tick(context, controller._provider)


def _generic_tick(controller, context):
    """The same tick on pydrake's calls with the scalar-generic stages (the reference)."""
    return controller._run_tick(context, controller._generic_provider())


def _compare(controller, context):
    fast = _fast_tick(controller, context)
    assert fast.projection == "rotated_kernel"
    generic = _generic_tick(controller, context)
    assert generic.projection == "nullspace"
    scale = max(1.0, np.abs(generic.tau).max())
    np.testing.assert_allclose(fast.tau, generic.tau, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(fast.lam, generic.lam, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(fast.task_error, generic.task_error, atol=1e-12)
    np.testing.assert_allclose(fast.J_c, generic.J_c, atol=1e-12)


@pytest.mark.parametrize("motion", ["joint", "task"])
def test_fast_tick_equals_generic_tick_lwr(motion):
    """LWR with a normal surface contact (mixed-kind rows): fast = generic for joint and task."""
    lwr = models.load("lwr")
    rng = np.random.default_rng(3)
    options = dict(kp=(100.0,), kd=(20.0,))
    if motion == "task":
        options = dict(task_frame="ee", task_axes="xy", posture_kp=10.0, posture_kd=2.0, delta=1.0)
    config = PidcConfig(
        contacts=(Contact("ee", "normal", (0.0, 0.0, 1.0)),), motion=motion, **options
    )
    controller = ProjectedInverseDynamicsController(lwr, config)
    context = controller.CreateDefaultContext()
    n = lwr.plant.num_velocities()
    q = lwr.default_q + 0.1 * rng.normal(size=n)
    size = n if motion == "joint" else 2
    _fix(
        controller,
        context,
        dict(
            state=np.r_[q, 0.3 * rng.normal(size=n)],
            position_desired=(q if motion == "joint" else 0.0) + 0.01 * rng.normal(size=size),
            velocity_desired=0.1 * rng.normal(size=size),
            acceleration_desired=0.1 * rng.normal(size=size),
            contact_force_desired=[20.0],
        ),
    )
    _compare(controller, context)


def _anymal_inputs(anymal, rng, active, quaternion_scale=1.0):
    """Seeded random ANYmal controller inputs: legs ± 0.05 rad, v ~ 0.2 N(0, 1), torso refs."""
    q = anymal.default_q.copy()
    q[:4] *= quaternion_scale
    q[7:] += 0.05 * rng.normal(size=q.size - 7)
    return dict(
        state=np.r_[q, 0.2 * rng.normal(size=anymal.plant.num_velocities())],
        position_desired=q[4:7] + 0.01 * rng.normal(size=3),
        velocity_desired=0.1 * rng.normal(size=3),
        acceleration_desired=0.1 * rng.normal(size=3),
        orientation_desired=[0.9, 0.1, 0.0, 0.0],
        contact_force_desired=[50.0, 60.0, 70.0, 80.0],
        contact_active=active,
    )


def test_fast_tick_equals_generic_tick_anymal_subset():
    """ANYmal with one foot lifted (an active subset of the point feet): fast = generic tick."""
    anymal = models.load("anymal")
    rng = np.random.default_rng(4)
    config = anymal_feet_pidc_config()
    controller = ProjectedInverseDynamicsController(anymal, config)
    context = controller.CreateDefaultContext()
    _fix(controller, context, _anymal_inputs(anymal, rng, [1.0, 1.0, 0.0, 1.0]))
    _compare(controller, context)


def _error_of(function, context):
    with pytest.raises((ContactError, ConfigError, NonFiniteInputError)) as info:
        function(context)
    return type(info.value), str(info.value)


def _hand_controller(hand, **options):
    """PIDC of the hand: rigid grasp, centroid forces, object pose task (``options`` added)."""
    return ProjectedInverseDynamicsController(
        hand,
        PidcConfig(
            contacts=tuple(Contact(f, "point", offset=(0.0, 0.0, 0.025)) for f in TIPS),
            constraint="rigid_grasp",
            object_frame="object",
            force_direction="centroid",
            motion="object",
            **options,
        ),
    )


@pytest.mark.parametrize(
    "bad",
    [
        dict(position_desired=[np.nan, 0.0, 0.3]),
        dict(velocity_desired=[0.0, np.inf, 0.0]),
        dict(orientation_desired=[np.nan, 0.0, 0.0, 0.0]),
        dict(orientation_desired=[0.0, 0.0, 0.0, 0.0]),
        dict(contact_force_desired=[60.0, -1.0, 60.0, 60.0]),
        dict(contact_force_desired=[60.0, 60.0, np.nan, 60.0], contact_active=[1.0, 1.0, 0.0, 1.0]),
        dict(object_model=[np.nan, 0.2, 0.2, 0.3, 0.0, 0.0, 0.0]),
    ],
)
def test_fast_tick_bad_input_raises_as_generic(hand, bad):
    """Bad input raises the generic tick's error (class and message) on the fast tick."""
    controller = _hand_controller(hand)
    context = controller.CreateDefaultContext()
    _fix(controller, context, hand_pidc_inputs(hand))
    _fast_tick(controller, context)  # caches the valid references (rotation, object model)
    _fix(controller, context, bad)
    generic = _error_of(lambda c: _generic_tick(controller, c), context)
    assert _error_of(lambda c: _fast_tick(controller, c), context) == generic


def _assert_same_fast_ticks(controllers, contexts, inputs):
    """Both controllers' fast ticks on ``inputs``: τ, λ equal to 1e-10 relative, J_c to 1e-12."""
    ticks = []
    for controller, context in zip(controllers, contexts):
        _fix(controller, context, inputs)
        ticks.append(_fast_tick(controller, context))
    scale = np.abs(ticks[1].tau).max()
    np.testing.assert_allclose(ticks[0].tau, ticks[1].tau, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(ticks[0].lam, ticks[1].lam, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(ticks[0].J_c, ticks[1].J_c, atol=1e-12)


@pytest.mark.parametrize("active", [[1.0] * 4, [1.0, 0.0, 1.0, 1.0]])
def test_forest_tick_equals_drake_call_tick(hand, active):
    """The hand's tick on the kinematic forest = the tick on Drake's calls (1e-10 relative).

    Seeded random states (a non-unit object quaternion included), all contacts and a subset.
    """
    rng = np.random.default_rng(11)
    posture = dict(posture_kp=5.0, posture_kd=10.0)
    with_forest, drake_calls = _hand_controller(hand, **posture), _hand_controller(hand, **posture)
    assert with_forest._provider.name == "forest", with_forest.model_terms_reason()
    drake_calls._provider = drake_calls._provider.drake  # the forest's Drake-call delegate
    contexts = [c.CreateDefaultContext() for c in (with_forest, drake_calls)]
    for _ in range(10):
        q = hand.default_q.copy()
        q[:28] += 0.05 * rng.normal(size=28)
        q[28:32] *= 1.0 + 0.1 * rng.random()  # non-unit quaternion
        inputs = dict(
            state=np.r_[q, 0.3 * rng.normal(size=34)],
            position_desired=[0.0, 0.0, 0.3] + 0.01 * rng.normal(size=3),
            velocity_desired=0.1 * rng.normal(size=3),
            acceleration_desired=0.1 * rng.normal(size=3),
            orientation_desired=[1.0, 0.0, 0.0, 0.0],
            contact_force_desired=[60.0, 70.0, 80.0, 90.0],
            contact_active=active,
            object_model=[9.2, 0.2, 0.2, 0.3, 0.0, 0.0, 0.0],
        )
        _assert_same_fast_ticks((with_forest, drake_calls), contexts, inputs)


def test_forest_tick_zero_object_quaternion_raises(hand):
    """A zero object quaternion in the state is a ContactError naming the port, not NaN τ."""
    controller = _hand_controller(hand)
    context = controller.CreateDefaultContext()
    q = hand.default_q.copy()
    q[28:32] = 0.0
    _fix(controller, context, dict(hand_pidc_inputs(hand), state=np.r_[q, np.zeros(34)]))
    with pytest.raises(ContactError, match="'state'.*quaternion"):
        controller.get_torque_output_port().Eval(context)


def test_estimator_forest_equals_drake_points(hand):
    """The estimator's forest points/velocities = Drake's body poses/velocities (1e-12).

    Also its output ports (the fused compiled tick) = the Drake-call path, for both sources.
    """
    from primo.systems.monitors.estimators import ObjectStateEstimator

    rng = np.random.default_rng(12)
    offsets = [(0.0, 0.0, 0.025)] * 4
    estimator = ObjectStateEstimator(hand, TIPS, "object", offsets=offsets)
    assert estimator._forest is not None
    for _ in range(10):
        q = hand.default_q.copy()
        q[:28] += 0.05 * rng.normal(size=28)
        x = np.r_[q, rng.normal(size=34)]
        forest = [a.copy() for a in estimator.estimate(x)]
        estimator._forest, saved = None, estimator._forest
        drake = estimator.estimate(x)
        estimator._forest = saved
        for a, b in zip(forest, drake):
            np.testing.assert_allclose(a, b, atol=1e-12)
    # The output ports: the fused compiled tick = the Drake-call path, both sources.
    names = ("state", "object_pose_estimated", "object_pose_true")
    for source in ("estimated", "true"):
        fused = ObjectStateEstimator(hand, TIPS, "object", offsets=offsets, source=source)
        drake = ObjectStateEstimator(hand, TIPS, "object", offsets=offsets, source=source)
        drake._forest = None
        for _ in range(5):
            q = hand.default_q.copy()
            q[:28] += 0.05 * rng.normal(size=28)
            x = np.r_[q, rng.normal(size=34)]
            values = []
            for estimator in (fused, drake):
                context = estimator.CreateDefaultContext()
                estimator.get_plant_state_input_port().FixValue(context, x)
                values.append([estimator.GetOutputPort(n).Eval(context).copy() for n in names])
            for a, b in zip(*values):
                np.testing.assert_allclose(a, b, atol=1e-12)


def test_pidc_torque_kernel_matches_lapack_basis_and_status_codes():
    """pidc_torque_kernel = pidc_torque_from_basis on numpy's QR basis (1e-12 relative).

    Seeded random full-row-rank J_c (12 × 34, six passive coordinates) and the fully actuated
    case; status codes for non-finite input, dependent rows and rank(B) < n_u.
    """
    from primo.systems.controllers.pidc.pidc_projection import pidc_torque_from_basis
    from primo.systems.controllers.pidc.projection_kernels import pidc_torque_kernel

    rng = np.random.default_rng(31)
    for passive in (PASSIVE, np.zeros(0, dtype=np.int64)):
        for _ in range(5):
            J_c = rng.normal(size=(M_ROWS, D))
            tau_u, tau_c = rng.normal(size=D), rng.normal(size=D)
            out = np.empty(D)
            assert pidc_torque_kernel(J_c, passive, tau_u, tau_c, out) == FUSED_OK
            Q1 = np.linalg.qr(J_c.T)[0]
            reference = pidc_torque_from_basis(Q1, passive, Q1.T @ (tau_u - tau_c), tau_u)[0]
            np.testing.assert_allclose(out, reference, atol=1e-12 * np.abs(reference).max())
    out = np.empty(D)
    J_c = rng.normal(size=(M_ROWS, D))
    bad = J_c.copy()
    bad[0, 0] = np.nan
    assert pidc_torque_kernel(bad, PASSIVE, tau_u, tau_c, out) == FUSED_NONFINITE
    dependent = J_c.copy()
    dependent[1] = 2.0 * dependent[0]
    assert pidc_torque_kernel(dependent, PASSIVE, tau_u, tau_c, out) == FUSED_DEPENDENT
    uncoupled = J_c.copy()
    uncoupled[:, PASSIVE] = 0.0  # the contacts do not reach the passive coordinates
    assert pidc_torque_kernel(uncoupled, PASSIVE, tau_u, tau_c, out) == FUSED_COUPLING


@pytest.mark.parametrize("case", ["random_states", "zero_quaternion"])
def test_forest_tick_equals_drake_call_tick_anymal(case):
    """ANYmal (a floating base with legs in the forest): forest tick = Drake-call tick (1e-10).

    Seeded random states with non-unit base quaternions and a lifted foot; a zero base
    quaternion is a ContactError naming the port, not NaN torques.
    """
    anymal = models.load("anymal")
    config = anymal_feet_pidc_config()
    with_forest = ProjectedInverseDynamicsController(anymal, config)
    assert with_forest._provider.name == "forest", with_forest.model_terms_reason()
    rng = np.random.default_rng(13)
    nv = anymal.plant.num_velocities()
    if case == "zero_quaternion":
        context = with_forest.CreateDefaultContext()
        q = anymal.default_q.copy()
        q[:4] = 0.0
        _fix(
            with_forest,
            context,
            dict(
                state=np.r_[q, np.zeros(nv)],
                position_desired=[0.0, 0.0, 0.5],
                velocity_desired=np.zeros(3),
                acceleration_desired=np.zeros(3),
                orientation_desired=[1.0, 0.0, 0.0, 0.0],
                contact_force_desired=[50.0] * 4,
            ),
        )
        with pytest.raises(
            ContactError, match=r"'state'.*quaternion \[0\.0, 0\.0, 0\.0, 0\.0\] is zero"
        ):
            with_forest.get_torque_output_port().Eval(context)
        return
    drake_calls = ProjectedInverseDynamicsController(anymal, config)
    drake_calls._provider = drake_calls._provider.drake  # the forest's Drake-call delegate
    contexts = [c.CreateDefaultContext() for c in (with_forest, drake_calls)]
    for k in range(10):
        active = [1.0, 1.0, 1.0 if k % 2 else 0.0, 1.0]
        inputs = _anymal_inputs(anymal, rng, active, quaternion_scale=1.0 + 0.2 * rng.random())
        _assert_same_fast_ticks((with_forest, drake_calls), contexts, inputs)


def test_point_diagnostics_kernel_equals_an_independent_cone_margin(hand):
    """Compiled point-contact diagnostics = μ f_n − ‖n × F‖ and ‖J_c q̇‖ (1e-9 N, 1e-12 m/s).

    The reference is written here with the cross product (‖f_t‖ = ‖n × F‖ for a unit n), not
    with ``contact_forces.cone_margin``'s projection F + f_n n, so a wrong formula in the one kernel
    both production callers share is caught (μ × 1.1 moves a margin by ≈ 0.1 μ f_n ≫ 1e-9 N).
    Seeded random hand states (some with a lifted contact, some pulling: margins < 0).
    """
    rng = np.random.default_rng(17)
    controller = _hand_controller(hand, mu=0.4)
    context = controller.CreateDefaultContext()
    for k in range(8):
        q = hand.default_q.copy()
        q[:28] += 0.03 * rng.normal(size=28)
        active = [1.0, 1.0, 0.0 if k % 3 == 0 else 1.0, 1.0]
        inputs = dict(
            hand_pidc_inputs(hand, float(rng.uniform(0.0, 80.0))),
            state=np.r_[q, 0.3 * rng.normal(size=34)],
            contact_active=active,
        )
        _fix(controller, context, inputs)
        tick = controller._result.Eval(context)
        index = np.flatnonzero(tick.active)
        normals = controller._active_normals(tick.active, index.size == 4, tick.p_WC, tick.p_WO)
        F = tick.lam.reshape(-1, 3)  # [N] the predicted contact forces
        n = np.asarray(normals, dtype=float).reshape(-1, 3)
        f_n = -np.einsum("ij,ij->i", n, F)  # > 0: pushing into the surface
        expected = 0.4 * f_n - np.linalg.norm(np.cross(n, F), axis=1)
        margin = controller.GetOutputPort("friction_margin").Eval(context)
        np.testing.assert_allclose(margin[index], expected, atol=1e-9)
        assert margin[np.setdiff1d(np.arange(4), index)].tolist() == [0.0] * (4 - index.size)
        violation = controller.GetOutputPort("friction_violation").Eval(context)[0]
        inside = bool(np.all((expected >= 0) & (f_n > 0)))
        assert violation == (0.0 if inside else 1.0)
        forces = controller.GetOutputPort("contact_force").Eval(context).reshape(4, 3)
        np.testing.assert_allclose(forces[index], tick.lam.reshape(-1, 3), atol=0)
        speed = controller.GetOutputPort("constraint_velocity").Eval(context)
        rate = (tick.J_c @ tick.v).reshape(-1, 3)
        np.testing.assert_allclose(speed[index], np.linalg.norm(rate, axis=1), atol=1e-12)


def test_point_rows_kernel_equals_numpy_formulas():
    """The point-contact kernel against numpy, term by term, on random frames and offsets.

    p_WC = p_WF + R_WF p_FC (every offset component nonzero); rigid grasp rows J_c + [S(r), −I]
    on the object's [ω_O, v_O] columns and J̇_c q̇ + ṙ × ω_O with ṙ = J_c v − v_O (before the
    columns change); centroid forces f (c − p)/‖c − p‖. Status 1 when a contact sits at the
    centroid, 2 for a negative magnitude (1e-14).
    """
    from scipy.spatial.transform import Rotation

    from primo.systems.controllers.pidc.contact import skew
    from primo.systems.controllers.pidc.kernels import point_rows_kernel

    rng = np.random.default_rng(11)
    b, nv, ov = 3, 12, 6  # object velocities [ω_O; v_O] at columns 6..11
    X = np.zeros((b, 3, 4))
    for k in range(b):
        X[k, :, :3] = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        X[k, :, 3] = rng.normal(size=3)
    offsets = rng.uniform(0.01, 0.05, size=(b, 3)) * rng.choice([-1, 1], size=(b, 3))
    index, f = np.arange(b), np.array([10.0, 20.0, 30.0])
    J_c, Jdot, v, p_WO = (
        rng.normal(size=(3 * b, nv)),
        rng.normal(size=3 * b),
        rng.normal(size=nv),
        rng.normal(size=3),
    )
    J_in, Jdot_in = J_c.copy(), Jdot.copy()
    status, p_WC, F_c = point_rows_kernel(J_c, Jdot, X, offsets, index, p_WO, v, ov, True, True, f)
    assert status == 0
    p_expected = np.array([X[k, :, 3] + X[k, :, :3] @ offsets[k] for k in range(b)])
    np.testing.assert_allclose(p_WC, p_expected, atol=1e-14)
    omega, v_O = v[ov : ov + 3], v[ov + 3 :]
    J_expected, Jdot_expected = J_in.copy(), Jdot_in.copy()
    for k in range(b):
        rows = slice(3 * k, 3 * k + 3)
        r_dot = J_in[rows] @ v - v_O
        J_expected[rows, ov : ov + 3] += skew(p_expected[k] - p_WO)
        J_expected[rows, ov + 3 :] -= np.eye(3)
        Jdot_expected[rows] += np.cross(r_dot, omega)
    np.testing.assert_allclose(J_c, J_expected, atol=1e-14)
    np.testing.assert_allclose(Jdot, Jdot_expected, atol=1e-13)
    center = p_expected.mean(axis=0)
    d = center - p_expected
    F_expected = (f[:, None] * d / np.linalg.norm(d, axis=1)[:, None]).reshape(-1)
    np.testing.assert_allclose(F_c, F_expected, atol=1e-13)
    # A contact at the centroid (status 1), a negative magnitude (status 2).
    X2 = X.copy()
    X2[:, :, 3] = 0.0
    zero = np.zeros((b, 3))
    args = (np.zeros((3 * b, nv)), np.zeros(3 * b))
    assert point_rows_kernel(*args, X2, zero, index, p_WO, v, ov, False, True, f)[0] == 1
    f_bad = np.array([10.0, -1.0, 30.0])
    assert point_rows_kernel(*args, X, offsets, index, p_WO, v, ov, False, True, f_bad)[0] == 2


def test_point_diagnostics_kernel_without_a_prediction_still_reports_every_speed():
    """Without predicted forces (λ empty) every active contact's speed is still reported.

    Forces and margins stay 0; speed[i] = ‖(J_c q̇)_k‖ (numpy, 1e-14) for all, not only the first.
    """
    from primo.systems.controllers.pidc.kernels import point_diagnostics_kernel

    rng = np.random.default_rng(9)
    B, nv = 4, 10
    indices = np.array([0, 2, 3])
    J_c, v = rng.normal(size=(3 * indices.size, nv)), rng.normal(size=nv)
    normals = np.tile([0.0, 0.0, 1.0], (indices.size, 1))
    forces, margin, speed = np.zeros((B, 3)), np.zeros(B), np.zeros(B)
    violation, status = point_diagnostics_kernel(
        np.zeros(0), normals, 0.5, J_c, v, indices, forces, margin, speed
    )
    assert (violation, status) == (False, 0)
    expected = np.zeros(B)
    expected[indices] = np.linalg.norm((J_c @ v).reshape(-1, 3), axis=1)
    np.testing.assert_allclose(speed, expected, rtol=1e-14)
    assert not forces.any() and not margin.any()


def test_point_diagnostics_kernel_flags_a_pull_at_zero_friction():
    """μ = 0 and a pure pull (f_t = 0, f_n < 0): margin 0, yet flagged (it does not push).

    A force in the cone must push: f_n > 0.
    """
    from primo.systems.controllers.pidc.kernels import point_diagnostics_kernel

    normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    lam = np.array([0.0, 0.0, -10.0, 0.0, 0.0, 5.0])  # push 10 N; pull 5 N (F along +n)
    forces, margin, speed = np.zeros((2, 3)), np.zeros(2), np.zeros(2)
    J_c, v = np.zeros((6, 3)), np.zeros(3)
    violation, status = point_diagnostics_kernel(
        lam, normals, 0.0, J_c, v, np.arange(2), forces, margin, speed
    )
    assert status == 0 and violation
    np.testing.assert_array_equal(margin, [0.0, 0.0])
    violation, _ = point_diagnostics_kernel(
        lam[:3], normals[:1], 0.0, J_c[:3], v, np.arange(1), forces, margin, speed
    )
    assert not violation  # the pushing one alone is inside (margin 0 at μ = 0)


def test_model_terms_provider_is_chosen_at_construction(hand):
    """One provider per controller, its reason recorded: forest, Drake (float) or generic."""
    from primo.systems.controllers.pidc.controller import StackOfTasksContactController

    controller = _hand_controller(hand)
    assert controller.model_terms_reason().startswith("forest: plant is a kinematic forest")
    assert controller.ToAutoDiffXd().model_terms_reason().startswith("drake (generic stages)")
    qp = _hand_controller(hand, force_distribution="qp")
    assert qp._provider.name == "drake" and "QP" in qp.model_terms_reason()
    lwr = models.load("lwr")
    config = PidcConfig(
        contacts=(Contact("ee", "normal", (0.0, 0.0, 1.0)),),
        motion="task",
        task_frame="ee",
        task_axes="xy",
    )
    assert ProjectedInverseDynamicsController(lwr, config)._provider.name == "drake_float"
    assert StackOfTasksContactController(lwr, config)._provider.name == "drake"


def test_in_place_stage_kernels_overwrite_their_outputs_and_equal_numpy():
    """point_rows_into / pose_motion_into on NaN-filled outputs: every output written, = numpy.

    The fused tick hands them views of a reused scratch array: point_rows_into must zero p_WC
    and F_c first (F_c stays 0 without centroid forces), pose_motion_into must write x̃,
    ẍ_cmd, the feedback and τ₀ entirely. Against numpy: x̃ = [p_ref − p; log(R_ref Rᵀ)] (the
    rotation vector by scipy), feedback = K x̃ + D ([v_ref; 0] − v[sel]), ẍ_cmd = [a_ref; 0]
    + feedback (PD law), τ₀ = h + M a_post − δ q̇ (1e-12).
    """
    from scipy.spatial.transform import Rotation

    from primo.systems.controllers.pidc.kernels import point_rows_into, pose_motion_into

    rng = np.random.default_rng(31)
    b, nv, nq = 3, 12, 12
    X = np.zeros((b, 3, 4))
    X[:, :, :3] = np.eye(3)
    X[:, :, 3] = rng.normal(size=(b, 3))
    p_WC, F_c = np.full((b, 3), np.nan), np.full(3 * b, np.nan)
    J_c, Jdot = rng.normal(size=(3 * b, nv)), rng.normal(size=3 * b)
    args = (J_c, Jdot, X, np.zeros((b, 3)), np.arange(b), np.zeros(3), rng.normal(size=nv), 0)
    assert point_rows_into(*args, False, False, np.ones(b), p_WC, F_c) == 0
    np.testing.assert_array_equal(p_WC, X[:, :, 3])
    np.testing.assert_array_equal(F_c, np.zeros(3 * b))
    # The pose task: a rotated body, references, posture on the last 6 velocities.
    R = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    R_ref = Rotation.from_rotvec([-0.05, 0.1, 0.02]).as_matrix()
    pose = np.c_[R, rng.normal(size=3)]
    p_ref, v_ref, a_ref = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    q, v = rng.normal(size=nq), rng.normal(size=nv)
    A = rng.normal(size=(nv, nv))
    M, h = A @ A.T + nv * np.eye(nv), rng.normal(size=nv)
    sel = np.array([3, 4, 5, 0, 1, 2])
    gains = rng.uniform(1.0, 10.0, size=12)
    params = np.array([0.5, 1.0, 20.0, 3.0])  # δ, nullspace bias, posture kp, kd
    posture_q, vi, qi = rng.normal(size=nq), np.arange(6, 12), np.arange(6, 12)
    outputs = [np.full(6, np.nan), np.full(6, np.nan), np.full(6, np.nan), np.full(nv, np.nan)]
    finite = pose_motion_into(
        p_ref, v_ref, a_ref, R_ref, pose, q, v, M, h, sel, gains, True, params, posture_q, vi,
        qi, *outputs,
    )  # fmt: skip
    assert finite
    error, a_cmd, feedback, tau_0 = outputs
    error_expected = np.r_[p_ref - pose[:, 3], Rotation.from_matrix(R_ref @ R.T).as_rotvec()]
    np.testing.assert_allclose(error, error_expected, atol=1e-12)
    error_dot = np.r_[v_ref, np.zeros(3)] - v[sel]
    feedback_expected = gains[:6] * error_expected + gains[6:] * error_dot
    np.testing.assert_allclose(feedback, feedback_expected, atol=1e-12)
    np.testing.assert_allclose(a_cmd, np.r_[a_ref, np.zeros(3)] + feedback_expected, atol=1e-12)
    a_post = np.zeros(nv)
    a_post[vi] = params[2] * (posture_q[qi] - q[qi]) - params[3] * v[vi]
    np.testing.assert_allclose(tau_0, h + M @ a_post - params[0] * v, atol=1e-12)
    outputs[1][:] = np.nan  # the impedance law: ẍ_cmd = [a_ref; 0], the feedback the wrench
    args = (p_ref, v_ref, a_ref, R_ref, pose, q, v, M, h, sel, gains, False, params)
    assert pose_motion_into(*args, posture_q, vi, qi, *outputs)
    np.testing.assert_array_equal(outputs[1], np.r_[a_ref, np.zeros(3)])
    np.testing.assert_allclose(outputs[2], feedback_expected, atol=1e-12)
