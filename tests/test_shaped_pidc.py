"""Tests of the Ψ-shaped DynGHC hierarchy inside PIDC (pidc/shaped_pidc.py, SP.1–SP.14)."""

import numpy as np
import pytest

from primo import models
from primo.systems.controllers.dynghc.controller import DynGhcController
from primo.systems.controllers.dynghc.task_spec import TaskSpec, make_task
from primo.systems.controllers.pidc.config import Contact, PidcConfig
from primo.systems.controllers.pidc.controller import ProjectedInverseDynamicsController
from primo.systems.controllers.pidc.pidc_projection import passive_array
from primo.systems.controllers.pidc.projection_kernels import FUSED_OK, rotated_pidc_kernel
from primo.systems.controllers.pidc.shaped_pidc import (
    ShapedPidcTorque,
    TaskAcceleration,
    shaped_pidc_torque,
)
from primo.systems.core.ports import FixInput
from primo.systems.dynamics.model_terms import ModelTerms

PLANAR4_TASKS = [
    TaskSpec("A", frame="tip", axes="yz", kp=200.0, kd=20.0, target=(-1.6, 0.0)),
    TaskSpec("B", frame="link2_end", axes="yz", kp=200.0, kd=20.0, target=(-0.8, 0.2)),
]
STRICT = np.array([[0.0, 0.0], [1.0, 0.0]])  # task 1 ▷ task 2
PASSIVE_BASE = 3  # planar floating base (x, z, θ): the first three coordinates are passive


def _close(actual, expected, tol):
    """Relative-to-scale comparison: |a − e| ≤ tol · max(1, max|e|) entrywise."""
    scale = max(1.0, float(np.abs(expected).max()))
    np.testing.assert_allclose(actual, expected, rtol=0.0, atol=tol * scale)


def _random_problem(rng, D, m, passive, dims):
    """Seeded M (SPD), h, J_c (m × D), J̇_c q̇, F_c,des, tasks and the actuation mask."""
    A = rng.normal(size=(D, D))
    M = A @ A.T + D * np.eye(D)
    h = rng.normal(size=D)
    J_c = rng.normal(size=(m, D))
    Jdot_c_v = rng.normal(size=m)
    F_des = rng.normal(size=m)
    tasks = [
        TaskAcceleration(rng.normal(size=(k, D)), rng.normal(size=k), rng.normal(size=k))
        for k in dims
    ]
    actuated = np.ones(D, dtype=bool)
    actuated[:passive] = False
    return M, h, J_c, Jdot_c_v, F_des, tasks, actuated


def _constrained_terms(M, J_c, Jdot_c_v):
    """W_c = M_c⁻¹N_c and q̈_b = M_c⁻¹Ṅ_c q̇ (eqs. 2.46–2.47) by numpy pinv/solve."""
    D = M.shape[0]
    N = np.eye(D) - np.linalg.pinv(J_c) @ J_c
    M_c = N @ M + np.eye(D) - N
    Ndot_v = -np.linalg.pinv(J_c) @ Jdot_c_v  # on the constraint J_c q̇ = 0
    return np.linalg.solve(M_c, N), np.linalg.solve(M_c, Ndot_v)


def _kkt(M, h, J_c, Jdot_c_v, tau, actuated):
    """Rigid-contact dynamics (SP.0): [M J_cᵀ; J_c 0][q̈; F_c] = [Sτ − h; −J̇_c q̇]."""
    m, D = J_c.shape
    K = np.block([[M, J_c.T], [J_c, np.zeros((m, m))]])
    solution = np.linalg.solve(K, np.r_[np.where(actuated, tau, 0.0) - h, -Jdot_c_v])
    return solution[:D], solution[D:]


def _pidc_tick(M, h, J_c, Jdot_c_v, F_des, task, tau_0, actuated):
    """τ of today's PIDC tick (eqs. 2.47, 2.48, 2.51, 5.7) from its numba kernel."""
    D = M.shape[0]
    status, tau, _ = rotated_pidc_kernel(
        M, h, J_c, Jdot_c_v, F_des, False, np.zeros(D), task.J, task.xdd_cmd - task.Jdot_v,
        np.zeros(task.J.shape[0]), False, tau_0, passive_array(actuated),
    )  # fmt: skip
    assert status == FUSED_OK
    return tau


@pytest.mark.parametrize("passive, m", [(0, 2), (PASSIVE_BASE, 4)])
def test_limit_a_one_unshaped_task_is_todays_pidc(rng, passive, m):
    """Limit A: K = 1, Ψ = 0 equals the PIDC tick with τ₀ = h (fixed and floating base, 1e-10)."""
    for _ in range(3):
        M, h, J_c, Jdot_c_v, F_des, tasks, actuated = _random_problem(rng, 7, m, passive, [3])
        tau = shaped_pidc_torque(M, h, J_c, Jdot_c_v, F_des, tasks, [[0.0]], actuated)
        expected = _pidc_tick(M, h, J_c, Jdot_c_v, F_des, tasks[0], h, actuated)
        _close(tau, expected, 1e-10)


@pytest.mark.parametrize("passive, m", [(0, 2), (PASSIVE_BASE, 4)])
def test_strict_second_task_is_pidc_with_its_torque_in_the_nullspace(rng, passive, m):
    """Strict 1 ▷ 2 equals the PIDC tick with τ₀ = h + τ₂ (N_t of eq. 2.51 = N'_{c,2}; 1e-10)."""
    M, h, J_c, Jdot_c_v, F_des, tasks, actuated = _random_problem(rng, 8, m, passive, [2, 2])
    tau = shaped_pidc_torque(M, h, J_c, Jdot_c_v, F_des, tasks, STRICT, actuated)
    W_c, qdd_b = _constrained_terms(M, J_c, Jdot_c_v)
    J_2, Jdot_2, xdd_2 = tasks[1]
    tau_2 = J_2.T @ np.linalg.solve(J_2 @ W_c @ J_2.T, xdd_2 - Jdot_2 - J_2 @ qdd_b)  # (SP.4)
    expected = _pidc_tick(M, h, J_c, Jdot_c_v, F_des, tasks[0], h + tau_2, actuated)
    _close(tau, expected, 1e-10)


def _model_tasks(model, x, specs, references=None):
    """M, h and the tasks (J, J̇q̇, ẍ_cmd) of ``specs`` at state x, from the task terms.

    ``references``: per spec (x_des, ẋ_des, ẍ_des) or None (the spec's target, at rest).
    """
    terms = ModelTerms(model.plant, model.plant.CreateDefaultContext())
    terms.set_state(x)
    tasks = []
    for spec, reference in zip(specs, references or [None] * len(specs)):
        m = len(spec.target)
        if reference is None:
            reference = (spec.target, np.zeros(m), np.zeros(m))
        state = make_task(model.plant, spec).Evaluate(
            terms, *(np.asarray(r, dtype=float) for r in reference)
        )
        tasks.append(TaskAcceleration(state.J, state.Jdot_v, state.acceleration_command()))
    return terms.mass_matrix(), terms.h(), tasks


def test_limit_a_lwr_equals_the_pidc_controller(rng):
    """Limit A on a real model: the LWR wiping a table (ee normal row, 5 N), ee x-y position task.

    ProjectedInverseDynamicsController (motion "task", τ₀ = h by default) gives the same τ (1e-10).
    """
    model = models.load("lwr")
    config = PidcConfig(
        contacts=(Contact("ee", "normal", (0.0, 0.0, 1.0)),),
        motion="task",
        task_frame="ee",
        task_axes="xy",
    )
    controller = ProjectedInverseDynamicsController(model, config)
    contact = TaskSpec("contact", frame="ee", axes="z", target=(0.0,))
    for _ in range(3):
        q = model.default_q + 0.3 * rng.normal(size=7)
        _, _, (row,) = _model_tasks(model, np.r_[q, np.zeros(7)], [contact])
        v = rng.normal(size=7)
        v -= np.linalg.pinv(row.J) @ (row.J @ v)  # q̇ on the constraint
        refs = dict(
            position_desired=[0.1, -0.2],
            velocity_desired=[0.05, 0.0],
            acceleration_desired=[0.3, 0.2],
            contact_force_desired=[5.0],  # [N] magnitude, pushing along −n
        )
        context = controller.CreateDefaultContext()
        for name, value in dict(state=np.r_[q, v], **refs).items():
            controller.GetInputPort(name).FixValue(context, np.asarray(value, dtype=float))
        expected = controller.get_torque_output_port().Eval(context)
        task = TaskSpec("ee", frame="ee", axes="xy", kp=100.0, kd=20.0)
        reference = [refs[f"{k}_desired"] for k in ("position", "velocity", "acceleration")]
        M, h, (row, motion) = _model_tasks(model, np.r_[q, v], [contact, task], [None, reference])
        actuated = np.ones(7, dtype=bool)
        tau = shaped_pidc_torque(M, h, row.J, row.Jdot_v, [-5.0], [motion], [[0.0]], actuated)
        _close(tau, expected, 1e-10)


@pytest.mark.parametrize("Psi", [STRICT, np.array([[0.0, 0.4], [0.6, 0.0]])])
def test_limit_b_no_contact_fixed_base_is_todays_dynghc(rng, Psi):
    """Limit B: J_c empty, S = I equals DynGhcController's h + Σ N'_i τ_i on planar4 (1e-10)."""
    model = models.load("planar4")
    controller = DynGhcController(model.plant, PLANAR4_TASKS, Psi)
    for _ in range(3):
        x = np.r_[model.default_q + rng.uniform(-0.3, 0.3, 4), rng.uniform(-0.5, 0.5, 4)]
        context = controller.CreateDefaultContext()
        FixInput(controller.get_state_input_port(), context, x)
        expected = controller.get_torque_output_port().Eval(context)
        M, h, tasks = _model_tasks(model, x, PLANAR4_TASKS)
        tau = shaped_pidc_torque(
            M, h, np.zeros((0, 4)), np.zeros(0), np.zeros(0), tasks, Psi, np.ones(4, dtype=bool)
        )
        _close(tau, expected, 1e-10)


def _check_hierarchy(M, h, J_c, Jdot_c_v, F_des, tasks, actuated):
    """The KKT checks of a strict 1 ▷ 2 hierarchy; returns the KKT contact wrench."""
    kernel = ShapedPidcTorque([t.J.shape[0] for t in tasks], M.shape[0])
    tick = kernel.evaluate(M, h, J_c, Jdot_c_v, F_des, tasks, STRICT, actuated)
    np.testing.assert_allclose(tick.tau[~actuated], 0.0, atol=1e-10)  # (I − S)τ = 0
    qdd, F_c = _kkt(M, h, J_c, Jdot_c_v, tick.tau, actuated)
    _close(J_c @ qdd + Jdot_c_v, np.zeros(J_c.shape[0]), 1e-10)  # eq. 2.32
    _close(qdd, tick.qdd, 1e-9)  # the actuated projection keeps the motion of τ_u (SP.2)
    J_1, Jdot_1, xdd_1 = tasks[0]
    _close(J_1 @ qdd + Jdot_1, xdd_1, 1e-9)  # (SP.11): the top task is exact
    # Task 2's share Δq̈ (against task 2 removed, α_22 = 1) lies in the constraint-consistent
    # nullspace of task 1, and it is not zero (task 2 does act).
    removed = kernel(M, h, J_c, Jdot_c_v, F_des, tasks, [[0.0, 0.0], [1.0, 1.0]], actuated)
    delta = qdd - _kkt(M, h, J_c, Jdot_c_v, removed, actuated)[0]
    assert np.abs(delta).max() > 1e-3
    _close(J_1 @ delta, np.zeros(J_1.shape[0]), 1e-9)
    _close(J_c @ delta, np.zeros(J_c.shape[0]), 1e-9)
    return F_c


def test_kkt_planar4_tip_contact_strict_hierarchy(rng):
    """planar4 with its tip on a horizontal surface (z row): KKT constraint 1e-10, top task 1e-9.

    Fixed base (S = I): the KKT contact force equals F_c,des (1e-9).
    """
    model = models.load("planar4")
    contact = TaskSpec("contact", frame="tip", axes="z", target=(0.0,))
    posture = TaskSpec("posture", kind="posture", kp=25.0, kd=10.0, target=(0.3, 0.2, 0.1, 0.0))
    for _ in range(3):
        q = model.default_q + rng.uniform(-0.3, 0.3, 4)
        _, _, (row,) = _model_tasks(model, np.r_[q, np.zeros(4)], [contact])
        v = rng.uniform(-0.5, 0.5, 4)
        v -= np.linalg.pinv(row.J) @ (row.J @ v)  # q̇ on the constraint
        x = np.r_[q, v]
        M, h, (row, *tasks) = _model_tasks(model, x, [contact, PLANAR4_TASKS[1], posture])
        F_des = np.array([-5.0])  # [N] pushing down on the surface (eq. 2.9 sign)
        F_c = _check_hierarchy(M, h, row.J, row.Jdot_v, F_des, tasks, np.ones(4, dtype=bool))
        _close(F_c, F_des, 1e-9)


def test_kkt_floating_base_strict_hierarchy_controls_internal_wrench(rng):
    """Planar floating base (3 passive), two point feet (4 rows): (SP.11) and (SP.14) at 1e-9.

    Controlled: the internal wrenches f with (I − S)J_cᵀf = 0, fᵀJ_cJ_cᵀ(F_c − F_c,des) = 0;
    the rest of F_c carries the base and differs from F_c,des.
    """
    for _ in range(3):
        M, h, J_c, Jdot_c_v, F_des, tasks, actuated = _random_problem(
            rng, 9, 4, PASSIVE_BASE, [2, 3]
        )
        F_c = _check_hierarchy(M, h, J_c, Jdot_c_v, F_des, tasks, actuated)
        _, _, Vt = np.linalg.svd(J_c[:, ~actuated].T)  # null((I − S)J_cᵀ): 4 − 3 = 1 direction
        internal = Vt[PASSIVE_BASE:].T
        _close(internal.T @ J_c @ J_c.T @ (F_c - F_des), np.zeros(1), 1e-9)
        assert np.abs(F_c - F_des).max() > 1e-3


@pytest.mark.parametrize("alpha", [0.3, 0.8])
def test_soft_priority_scales_constrained_coupling(rng, alpha):
    """(SP.10): J_1 W_c N'_{c,2} τ_2 = (1 − α_21) J_1 W_c τ_2 (eq. 4.31, constrained space)."""
    M, h, J_c, Jdot_c_v, F_des, tasks, actuated = _random_problem(rng, 9, 3, PASSIVE_BASE, [2, 3])
    Psi = np.array([[0.0, 0.0], [alpha, 0.0]])
    tick = ShapedPidcTorque([2, 3], 9).evaluate(M, h, J_c, Jdot_c_v, F_des, tasks, Psi, actuated)
    W_c, _ = _constrained_terms(M, J_c, Jdot_c_v)
    shaped_2 = tick.tau_u - h - tick.task_torques[:, 0]  # N'_{c,2} τ_2 (N'_{c,1} = I)
    J_1 = tasks[0].J
    _close(J_1 @ W_c @ shaped_2, (1.0 - alpha) * J_1 @ W_c @ tick.task_torques[:, 1], 1e-9)


def test_mismatched_sizes_raise(rng):
    """J̇_c q̇ / F_c,des sizes must match J_c's rows, task dims the kernel's."""
    M, h, J_c, Jdot_c_v, F_des, tasks, actuated = _random_problem(rng, 7, 2, 0, [3])
    with pytest.raises(ValueError):
        shaped_pidc_torque(M, h, J_c, Jdot_c_v[:1], F_des, tasks, [[0.0]], actuated)
    with pytest.raises(ValueError):
        ShapedPidcTorque([2], 7)(M, h, J_c, Jdot_c_v, F_des, tasks, [[0.0]], actuated)


def test_task_direction_inside_the_constrained_space_is_dropped(rng):
    """A task row in range(J_cᵀ) (Λ_c⁻¹ singular) is dropped by the pseudoinverse of (SP.4).

    A 3-row task whose third row is the constraint row itself: the other two rows reach their
    commanded acceleration (KKT, 1e-9), the constraint holds, and τ stays finite and moderate.
    """
    M, h, J_c, Jdot_c_v, F_des, tasks, actuated = _random_problem(rng, 7, 1, 0, [2])
    J, Jdot_v, xdd = tasks[0]
    task = TaskAcceleration(np.vstack([J, J_c]), np.r_[Jdot_v, 0.0], np.r_[xdd, 1.0])
    tau = shaped_pidc_torque(M, h, J_c, Jdot_c_v, F_des, [task], [[0.0]], actuated)
    assert np.abs(tau).max() < 1e3
    qdd, F_c = _kkt(M, h, J_c, Jdot_c_v, tau, actuated)
    _close(J @ qdd + Jdot_v, xdd, 1e-9)
    _close(J_c @ qdd + Jdot_c_v, np.zeros(1), 1e-10)
    _close(F_c, F_des, 1e-9)
