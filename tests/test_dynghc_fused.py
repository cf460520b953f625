"""DynGHC's fused forest torque (systems/controllers/dynghc/fused_tick.py) against the staged tick.

The fused kernel must give the staged forest tick's torque (it calls the same kernels in the
same order) and the literal Alg. 1 on Drake's terms; every tick it declines (a rank-deficient
task, a soft Ψ with several groups, bad input) must run the staged tick.
"""

import numpy as np
import pytest
from test_dynghc import LWR_TASKS, _reference_torque

from primo import models
from primo.systems.controllers.dynghc.controller import DynGhcController
from primo.systems.controllers.dynghc.forest_task_kernel import (
    _forest_task_kernel,
    _forest_task_torques,
)
from primo.systems.controllers.dynghc.fused_tick import FUSED_OK, dynghc_fused_torque_kernel
from primo.systems.controllers.dynghc.projectors import DEFAULT_EPS
from primo.systems.controllers.dynghc.task_spec import TaskSpec
from primo.systems.core.errors import NonFiniteInputError
from primo.systems.core.ports import FixInput

EE_POSTURE = [
    TaskSpec("ee", frame="ee", kp=100.0, kd=20.0, target=(-0.5, -0.2, 0.5)),
    TaskSpec("posture", kind="posture", kp=25.0, kd=10.0, target=(0.0, 0.5, 0.0, -1.2, 0, 0.6, 0)),
]
EE_WRIST_POSTURE = [
    TaskSpec("ee", frame="ee", axes="xz", kp=100.0, kd=20.0, law="impedance"),
    TaskSpec("wrist", kind="posture", joints=(4, 5, 6), kp=30.0, kd=8.0),
    TaskSpec("posture", kind="posture", kp=25.0, kd=10.0, law="impedance"),
]


def _state(rng, model):
    q = model.default_q + rng.uniform(-0.3, 0.3, model.plant.num_positions())
    return np.r_[q, rng.uniform(-0.5, 0.5, model.plant.num_velocities())]


def _context(controller, x):
    context = controller.CreateDefaultContext()
    FixInput(controller.get_state_input_port(), context, x)
    return context


def _fused_status(controller, context):
    """The fused kernel's status at ``context`` (FUSED_OK: the fused path computed the torque)."""
    inputs = controller._fused_inputs.Eval(context)
    if not inputs:
        return None
    x = np.array(controller.get_state_input_port().Eval(context))
    return dynghc_fused_torque_kernel(controller._fused_packed, x, *inputs)


def _staged_torque(controller, context):
    """The torque h + Σ N'_i τ_i of the staged forest tick (its cache entry), in actuator order."""
    tick = controller._tick_cache.Eval(context)
    return (tick.h + tick.combined)[controller._actuated_v]


@pytest.mark.parametrize(
    "specs, Psi",
    [
        (EE_POSTURE, [[0, 0], [1, 0]]),  # ee ▷ posture (the peers benchmark's tick)
        (EE_POSTURE, [[0, 1], [0, 0]]),  # posture ▷ ee: one group, rows not in stack order
        (EE_WRIST_POSTURE, [[0, 0, 0], [1, 0, 0], [1, 1, 0]]),
        # posture ▷ ee ▷ wrist with a soft 0.9: still one group ([posture, ee] rows)
        (EE_WRIST_POSTURE, [[0, 0, 1], [0.9, 0, 1], [0, 0, 0]]),
    ],
)
@pytest.mark.parametrize("weighting", ["inverse_inertia", "identity"])
def test_fused_torque_equals_the_staged_tick_and_the_literal_alg1(rng, specs, Psi, weighting):
    """One-group Ψ: the fused kernel runs and equals the staged tick (1e-12) and Alg. 1 (1e-9).

    Both ticks factor M once per stage (the fused tick shares one factor between its task and
    single-group stages, the staged tick factors it again and whitens by the same solves), so
    1e-12 relative holds; the bits agree in practice, but the test does not require it.
    """
    model = models.load("lwr")
    Psi = np.asarray(Psi, float)
    controller = DynGhcController(model.plant, specs, Psi, weighting)
    assert controller.fused_tick_reason().startswith("fused compiled tick")
    for _ in range(8):
        x = _state(rng, model)
        context = _context(controller, x)
        assert _fused_status(controller, context) == FUSED_OK
        tau = controller.get_torque_output_port().Eval(context)
        staged = _staged_torque(controller, context)
        scale = np.abs(staged).max()
        np.testing.assert_allclose(tau, staged, rtol=0, atol=1e-12 * scale)
        if all(s.law == "pd" for s in specs):  # the literal reference forms PD forces
            expected, _, _, _ = _reference_torque(model, specs, x, Psi, weighting)
            np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-9 * scale)


def test_declined_ticks_take_the_staged_tick(rng):
    """A soft Ψ (several groups) and the rank-2 elbow task are computed by the staged tick."""
    model = models.load("lwr")
    soft = np.array([[0, 0.2, 0.7], [0.5, 0, 0.3], [1, 0.6, 0]])
    controller = DynGhcController(model.plant, LWR_TASKS, soft)
    x = _state(rng, model)
    context = _context(controller, x)
    assert _fused_status(controller, context) is None  # no single group: not even tried
    np.testing.assert_array_equal(
        controller.get_torque_output_port().Eval(context), _staged_torque(controller, context)
    )
    strict = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], float)
    controller = DynGhcController(model.plant, LWR_TASKS, strict)
    context = _context(controller, x)
    assert _fused_status(controller, context) not in (None, FUSED_OK)  # the elbow's rank 2
    tau = controller.get_torque_output_port().Eval(context)
    expected, _, _, _ = _reference_torque(model, LWR_TASKS, x, strict, "inverse_inertia")
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-8 * np.abs(expected).max())


def test_fused_torque_follows_the_priorities_port_and_new_references(rng):
    """The fused inputs' cache entry follows a new Ψ and new references on the same context."""
    model = models.load("lwr")
    controller = DynGhcController(model.plant, EE_POSTURE, np.array([[0, 0], [1, 0]], float))
    x = _state(rng, model)
    context = _context(controller, x)
    torque = controller.get_torque_output_port()
    before = np.array(torque.Eval(context))
    controller.get_priorities_input_port().FixValue(context, [0.0, 1.0, 0.0, 0.0])
    swapped = np.array(torque.Eval(context))
    reference = DynGhcController(model.plant, EE_POSTURE, np.array([[0, 1], [0, 0]], float))
    np.testing.assert_array_equal(swapped, reference.get_torque_output_port().Eval(
        _context(reference, x)))  # fmt: skip
    assert np.abs(swapped - before).max() > 1e-6
    target = rng.uniform(-0.5, 0.5, 3)
    controller.GetInputPort("ee.position_desired").FixValue(context, target)
    moved = np.array(torque.Eval(context))
    fresh = _context(reference, x)
    reference.GetInputPort("ee.position_desired").FixValue(fresh, target)
    np.testing.assert_array_equal(moved, reference.get_torque_output_port().Eval(fresh))


def test_fused_path_names_bad_input_and_is_chosen_with_a_reason(rng):
    """A NaN state raises NonFiniteInputError (staged tick); orientation tasks: no fused tick."""
    model = models.load("lwr")
    controller = DynGhcController(model.plant, EE_POSTURE, np.array([[0, 0], [1, 0]], float))
    x = _state(rng, model)
    x[3] = np.nan
    context = controller.CreateDefaultContext()
    controller.get_state_input_port().FixValue(context, x)
    with pytest.raises(NonFiniteInputError, match="'state'"):
        controller.get_torque_output_port().Eval(context)
    specs = [TaskSpec("R", kind="orientation", frame="ee"), TaskSpec("C", kind="posture")]
    assert "staged tick" in DynGhcController(model.plant, specs).fused_tick_reason()
    autodiff = controller.ToAutoDiffXd()
    assert "staged tick" in autodiff.fused_tick_reason()


def test_an_up_to_date_staged_tick_is_reused_by_the_torque(rng):
    """An output evaluated first (the staged tick) makes ``torque`` reuse that tick (1e-12)."""
    model = models.load("lwr")
    controller = DynGhcController(model.plant, EE_POSTURE, np.array([[0, 0], [1, 0]], float))
    context = _context(controller, _state(rng, model))
    controller.get_error_output_port("ee").Eval(context)
    assert not controller._tick_cache.is_out_of_date(context)
    tau = controller.get_torque_output_port().Eval(context)
    staged = _staged_torque(controller, context)
    np.testing.assert_allclose(tau, staged, rtol=0, atol=1e-12 * np.abs(staged).max())


def test_task_stage_by_triangular_solves_equals_the_inverse_inertia_route(rng):
    """τ_i = J_iᵀ Λ_i (ẍ_cmd − J̇ q̇) from M's factor alone (no M⁻¹) equals numpy's M⁻¹ route.

    :func:`_forest_task_torques` (eqs. 2.13 / 2.16, Λ_i = (J_i M⁻¹ J_iᵀ)⁻¹ by triangular
    solves, Λ = M for the full posture) against np.linalg.inv on the same M, J: 1e-10
    relative. The whitened rows and the factor it returns are checked too.
    """
    nv, H = 7, 10
    for _ in range(5):
        A = rng.normal(size=(nv, nv))
        M = A @ A.T + nv * np.eye(nv)
        J_P, Jdot_v_P = rng.normal(size=(3, nv)), rng.normal(size=3)
        p_WP, q, v = rng.normal(size=3), rng.normal(size=nv), rng.normal(size=nv)
        references = rng.normal(size=(3, H))
        rows = np.r_[0:3, 0:nv].astype(np.int64)
        kinds, laws = np.array([0, 2]), np.array([0, 1])  # position PD, full posture impedance
        starts = np.array([0, 3, H])
        kp, kd = rng.uniform(1, 100, H), rng.uniform(1, 20, H)
        C, Yt, M_inv = np.zeros((nv, nv)), np.empty((nv, H)), np.empty((nv, nv))
        J_aug = np.empty((H, nv))
        stacks = [np.empty(H) for _ in range(5)]
        torques, status = np.empty((nv, 2)), np.empty(2, dtype=np.int64)
        head = (M, J_P, Jdot_v_P, p_WP, q, v, references, rows, rows, kinds, laws, starts, kp, kd)
        floor = DEFAULT_EPS**2  # (TI.1)
        assert _forest_task_torques(*head, 1e12, floor, C, Yt, J_aug, *stacks, torques, status)
        copy = torques.copy()
        assert _forest_task_kernel(*head, 1e12, floor, M_inv, J_aug, *stacks, copy, status)
        Jdot_v, x, xdot, error, error_dot = stacks
        Mi = np.linalg.inv(M)
        np.testing.assert_allclose(M_inv, Mi, rtol=0, atol=1e-10 * np.abs(Mi).max())
        np.testing.assert_allclose(C @ C.T, M, rtol=0, atol=1e-10 * np.abs(M).max())
        np.testing.assert_allclose(Yt.T @ Yt, J_aug @ Mi @ J_aug.T, rtol=0, atol=1e-10)
        J = J_aug[:3]
        command = references[2, :3] + kp[:3] * error[:3] + kd[:3] * error_dot[:3] - Jdot_v[:3]
        tau_ee = J.T @ (np.linalg.inv(J @ Mi @ J.T) @ command)
        post = slice(3, H)
        F = M @ (references[2, post] - Jdot_v[post])
        F += kp[post] * error[post] + kd[post] * error_dot[post]
        for tau, expected in ((torques[:, 0], tau_ee), (torques[:, 1], J_aug[post].T @ F)):
            np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
        assert np.all(status == 0)


def test_fused_tick_writes_its_scratch_before_reading_it(rng):
    """Ticks after a NaN- (then 7.0-) poisoned forest scratch and u are bit-equal to clean ticks.

    The packed array's forest workspace and u are shared by every tick of a controller: a
    tick must write each entry before it reads it. The poisoned controller's kernel must
    still return FUSED_OK (no fallback to the staged tick) and its torque must equal an
    unpoisoned twin's bit for bit and the staged tick's (1e-12 relative).
    """
    model = models.load("lwr")
    Psi = np.array([[0, 0], [1, 0]], float)
    poisoned, clean = (DynGhcController(model.plant, EE_POSTURE, Psi) for _ in range(2))
    shared = poisoned._forest.workspace().size + poisoned._u.size  # the packed array's end
    scratch = poisoned._fused_packed[poisoned._fused_packed.size - shared :]
    assert np.shares_memory(scratch, poisoned._u)
    for poison in (np.nan, 7.0, np.nan):
        x = _state(rng, model)
        contexts = [_context(c, x) for c in (poisoned, clean)]
        scratch[:] = poison
        assert _fused_status(poisoned, contexts[0]) == FUSED_OK
        scratch[:] = poison
        torques = [
            c.get_torque_output_port().Eval(ctx).copy()
            for c, ctx in zip((poisoned, clean), contexts)
        ]
        np.testing.assert_array_equal(torques[0], torques[1])
        np.testing.assert_array_equal(poisoned._u, torques[0])  # this tick ran the kernel
        staged = _staged_torque(poisoned, contexts[0])
        np.testing.assert_allclose(torques[0], staged, rtol=0, atol=1e-12 * np.abs(staged).max())


def test_cached_fused_ticks_share_no_memory_and_keep_the_state(rng):
    """Two contexts' cached torques are their own arrays: a later tick changes neither, nor x."""
    model = models.load("lwr")
    controller = DynGhcController(model.plant, EE_POSTURE, np.array([[0, 0], [1, 0]], float))
    xs = [_state(rng, model) for _ in range(2)]
    contexts = [_context(controller, x) for x in xs]
    torque = controller.get_torque_output_port()
    first = [torque.Eval(context).copy() for context in contexts]
    controller.get_state_input_port().FixValue(contexts[1], _state(rng, model))  # a third tick
    third = torque.Eval(contexts[1])
    assert not np.array_equal(third, first[1])
    tau0 = torque.Eval(contexts[0])
    np.testing.assert_array_equal(tau0, first[0])
    for tau in (tau0, third):
        assert not np.shares_memory(tau, controller._fused_packed)
    np.testing.assert_array_equal(controller.get_state_input_port().Eval(contexts[0]), xs[0])
    staged = _staged_torque(controller, contexts[0])
    np.testing.assert_allclose(tau0, staged, rtol=0, atol=1e-12 * np.abs(staged).max())
