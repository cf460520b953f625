"""Tests of the ch. 4 controllers (extended SoT eq. 4.4/4.24, (Dyn)GHC eq. 4.26) and schedules."""

import numpy as np
import pytest
from pydrake.autodiffutils import InitializeAutoDiff
from pydrake.systems.framework import DiagramBuilder

from primo import models
from primo.systems.controllers.dynghc.controller import DynGhcController
from primo.systems.controllers.dynghc.extended_sot import ExtendedStackOfTasks, ShapingError
from primo.systems.controllers.dynghc.prioritized import coupling_matrix
from primo.systems.controllers.dynghc.priority_projector import (
    PriorityMatrixError,
    dynghc_projector,
)
from primo.systems.controllers.dynghc.priority_schedule import (
    ActivationRamp,
    PrioritySchedule,
    PriorityTransition,
    sigmoid_transition,
)
from primo.systems.controllers.dynghc.projectors import augmented_nullspaces
from primo.systems.controllers.dynghc.task_inertia import task_inertia_pinv
from primo.systems.controllers.dynghc.task_spec import TaskSpec
from primo.systems.controllers.tasks import operational_space_force
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import FixInput
from primo.systems.core.scalar import values_of

PLANAR4_TASKS = [
    TaskSpec("A", frame="tip", axes="yz", kp=200.0, kd=20.0, target=(-1.6, 0.0)),
    TaskSpec("B", frame="link2_end", axes="yz", kp=200.0, kd=20.0, target=(-0.8, 0.0)),
]
LWR_TASKS = [
    TaskSpec("A", frame="ee", kp=100.0, kd=20.0, target=(-0.55, -0.25, 0.45)),
    TaskSpec("B", frame="elbow", kp=100.0, kd=20.0, target=(-0.2, 0.2, 0.593)),
    TaskSpec("C", kind="posture", kp=25.0, kd=10.0, target=(0.0, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0)),
]


def _state(rng, model):
    q = model.default_q + rng.uniform(-0.3, 0.3, model.plant.num_positions())
    return np.r_[q, rng.uniform(-0.5, 0.5, model.plant.num_velocities())]


def _context(controller, x):
    context = controller.CreateDefaultContext()
    FixInput(controller.get_state_input_port(), context, x)
    return context


def _reference_torque(model, specs, x, Psi, weighting):
    """τ = h + Σ N'_i τ_i with N'_i formed by the literal Alg. 1 (dynghc_projector)."""
    from primo.systems.controllers.dynghc.task_spec import make_task
    from primo.systems.dynamics.model_terms import ModelTerms

    plant = model.plant
    context = plant.CreateDefaultContext()
    terms = ModelTerms(plant, context)
    terms.set_state(x)
    M = terms.mass_matrix()
    M_inv = np.linalg.inv(M)
    states = []
    for spec in specs:
        task = make_task(plant, spec)
        states.append(task.Evaluate(terms, spec.target, np.zeros(task.dim), np.zeros(task.dim)))
    J_aug = np.vstack([s.J for s in states])
    dims = [s.dim for s in states]
    W = M_inv if weighting == "inverse_inertia" else None
    tau = terms.h().copy()
    projected = []
    for i, s in enumerate(states):
        # Λ = (J M⁻¹ Jᵀ)⁺ by numpy's SVD with the controller's rank rule stated independently
        # (singular values ≤ 1e-9 σ_max dropped; the rank-2 elbow task's third is ≤ 1e-16 σ_max,
        # its second 0.4–0.6 σ_max): not the controller's own eigvalsh-based task_inertia_pinv.
        Lambda = np.linalg.pinv(s.J @ M_inv @ s.J.T, rcond=1e-9)
        F = operational_space_force(s, M_inv, np.zeros(plant.num_velocities()), Lambda)
        projected.append(dynghc_projector(W, Psi[i], J_aug, dims) @ (s.J.T @ F))
        tau = tau + projected[-1]
    return tau, projected, states, M_inv


@pytest.mark.parametrize("weighting", ["inverse_inertia", "identity"])
@pytest.mark.parametrize("alpha", [0.0, 0.3, 1.0])
def test_dynghc_torque_matches_literal_alg1_planar4(rng, weighting, alpha):
    """The fast float path equals h + Σ N'_i τ_i with N'_i from the literal Alg. 1 (1e-9 rel)."""
    model = models.load("planar4")
    Psi = np.array([[0.0, alpha], [1.0 - alpha, 0.0]])
    controller = DynGhcController(model.plant, PLANAR4_TASKS, Psi, weighting)
    for _ in range(3):
        x = _state(rng, model)
        tau = controller.get_torque_output_port().Eval(_context(controller, x))
        expected, _, _, _ = _reference_torque(model, PLANAR4_TASKS, x, Psi, weighting)
        np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())


def test_dynghc_lwr_three_tasks_with_rank_deficient_elbow(rng):
    """LWR A ▷ B ▷ C (eq. 4.34) incl. the rank-2 elbow task equals the literal Alg. 1 (1e-8)."""
    model = models.load("lwr")
    Psi = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    controller = DynGhcController(model.plant, LWR_TASKS, Psi)
    x = _state(rng, model)
    tau = controller.get_torque_output_port().Eval(_context(controller, x))
    expected, _, _, _ = _reference_torque(model, LWR_TASKS, x, Psi, "inverse_inertia")
    np.testing.assert_allclose(tau, expected, rtol=1e-8, atol=1e-8 * np.abs(expected).max())


def test_task_inertia_pinv_matches_numpy_pinv_for_rank_deficient_task(rng):
    """Λ of the LWR's rank-2 elbow task equals numpy's pinv(J M⁻¹ Jᵀ) (1e-8 relative)."""
    from primo.systems.dynamics.model_terms import ModelTerms

    model = models.load("lwr")
    terms = ModelTerms(model.plant, model.plant.CreateDefaultContext())
    terms.set_state(_state(rng, model))
    J = terms.jacobian_translational(model.frame("elbow"))
    M = terms.mass_matrix()
    M_inv = np.linalg.inv(M)
    assert np.linalg.matrix_rank(J, tol=1e-10) == 2
    expected = np.linalg.pinv(J @ M_inv @ J.T, rcond=1e-10)
    np.testing.assert_allclose(
        task_inertia_pinv(J, M_inv, M), expected, rtol=1e-8, atol=1e-8 * np.abs(expected).max()
    )


def test_strict_dynghc_lower_task_has_null_effect_on_higher(rng):
    """Eq. 4.30: with α_BA = 1 and W = M⁻¹, ‖J_A M⁻¹ N'_B τ_B‖ ≈ 0; with W = I it is not."""
    model = models.load("planar4")
    Psi = np.array([[0.0, 0.0], [1.0, 0.0]])
    x = _state(rng, model)
    norms = {}
    for weighting in ("inverse_inertia", "identity"):
        controller = DynGhcController(model.plant, PLANAR4_TASKS, Psi, weighting)
        context = _context(controller, x)
        norms[weighting] = controller.get_coupling_norms_output_port().Eval(context).reshape(2, 2)
        own = norms[weighting][1, 1]
    assert norms["inverse_inertia"][1, 0] < 1e-10 * max(own, 1.0)
    assert norms["identity"][1, 0] > 1e-3


def test_coupling_blocks_match_eq_4_29_and_sum_to_task_acceleration(rng):
    """coupling_{i→j} = J_j M⁻¹ N'_i τ_i (eq. 4.29) and Σ_i coupling_{i→j} + J̇_j q̇ = ẍ_j."""
    model = models.load("planar4")
    Psi = np.array([[0.0, 0.4], [0.6, 0.0]])
    controller = DynGhcController(model.plant, PLANAR4_TASKS, Psi)
    x = _state(rng, model)
    context = _context(controller, x)
    blocks = coupling_matrix(controller.get_coupling_output_port().Eval(context), (2, 2))
    _, projected, states, M_inv = _reference_torque(model, PLANAR4_TASKS, x, Psi, "inverse_inertia")
    for i in range(2):
        for j in range(2):
            np.testing.assert_allclose(
                blocks[i][j], states[j].J @ M_inv @ projected[i], rtol=1e-8, atol=1e-8
            )
    for j, name in enumerate("AB"):
        acceleration = controller.get_acceleration_output_port(name).Eval(context)
        np.testing.assert_allclose(
            acceleration, blocks[0][j] + blocks[1][j] + states[j].Jdot_v, rtol=1e-9, atol=1e-9
        )


def test_task_acceleration_output_matches_plant_forward_dynamics(rng):
    """<task>.acceleration equals J v̇ + J̇ v with v̇ from Drake's continuous plant (1e-8).

    At a state near the targets, so that |u| stays below planar4's 1000 N·m effort limit, which
    the plant enforces by clamping.
    """
    builder = DiagramBuilder()
    sim = models.load("planar4", builder=builder)
    controller = builder.AddSystem(
        DynGhcController(models.load("planar4").plant, PLANAR4_TASKS, [[0, 0.5], [0.5, 0]])
    )
    builder.Connect(sim.plant.get_state_output_port(), controller.get_state_input_port())
    builder.Connect(controller.get_torque_output_port(), sim.plant.get_actuation_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    q_near = np.array([0.9273, 1.2870, -1.2870, 1.2870])  # both targets reached
    x = np.r_[q_near + rng.uniform(-0.05, 0.05, 4), rng.uniform(-0.3, 0.3, 4)]
    plant_context = sim.plant.GetMyMutableContextFromRoot(context)
    sim.plant.SetPositionsAndVelocities(plant_context, x)
    vdot = diagram.EvalTimeDerivatives(context).CopyToVector()[4:]
    from primo.systems.dynamics.model_terms import ModelTerms

    terms = ModelTerms(sim.plant, plant_context)
    frame = sim.plant.GetFrameByName("tip")
    expected = (terms.jacobian_translational(frame) @ vdot + terms.jdot_v_translational(frame))[1:]
    controller_context = controller.GetMyContextFromRoot(context)
    assert np.abs(controller.get_torque_output_port().Eval(controller_context)).max() < 1000.0
    actual = controller.get_acceleration_output_port("A").Eval(controller_context)
    np.testing.assert_allclose(actual, expected, rtol=1e-8, atol=1e-8)


def test_extended_sot_full_activation_is_classical_sot_and_strict_dynghc(rng):
    """Eq. 4.4/4.24 with T_i = I equals h + Σ N_i τ_i with eq. 2.29 and strict DynGHC (1e-9)."""
    model = models.load("planar4")
    x = _state(rng, model)
    for shaping in ("wrench", "acceleration"):
        sot = ExtendedStackOfTasks(model.plant, PLANAR4_TASKS, shaping=shaping)
        tau = sot.get_torque_output_port().Eval(_context(sot, x))
        strict = DynGhcController(model.plant, PLANAR4_TASKS, [[0, 0], [1, 0]])
        tau_dynghc = strict.get_torque_output_port().Eval(_context(strict, x))
        expected, _, states, M_inv = _reference_torque(
            model, PLANAR4_TASKS, x, np.array([[0, 0], [1, 0]]), "inverse_inertia"
        )
        N = augmented_nullspaces([s.J for s in states], M_inv)
        # dynamic consistency of eq. 2.29 with W = M⁻¹: task 2's torque through N_2 causes no
        # acceleration of task 1, J_1 M⁻¹ N_2 J_2ᵀ = 0 (1e-9 of ‖J_1 M⁻¹ J_2ᵀ‖)
        coupling = states[0].J @ M_inv @ states[1].J.T
        np.testing.assert_allclose(
            states[0].J @ M_inv @ N[1] @ states[1].J.T, 0, atol=1e-9 * np.abs(coupling).max()
        )
        np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
        np.testing.assert_allclose(tau, tau_dynghc, rtol=1e-9, atol=1e-9 * np.abs(expected).max())


@pytest.mark.parametrize("shaping", ["wrench", "acceleration"])
def test_damped_extended_sot_is_dls_eq_2_31(rng, shaping):
    """Damping z, T = I: τ = h + Σ N_DLS,i J_iᵀ (J_i M⁻¹ J_iᵀ + z² I)⁻¹ ẍ_i (eq. 2.31, 1e-9)."""
    from primo.systems.controllers.dynghc.shaped_projectors import dls_nullspace
    from primo.systems.controllers.dynghc.task_spec import make_task
    from primo.systems.dynamics.model_terms import ModelTerms

    model = models.load("planar4")
    x = _state(rng, model)
    z = 0.3
    sot = ExtendedStackOfTasks(model.plant, PLANAR4_TASKS, shaping=shaping, damping=z)
    tau = sot.get_torque_output_port().Eval(_context(sot, x))
    terms = ModelTerms(model.plant, model.plant.CreateDefaultContext())
    terms.set_state(x)
    M_inv = np.linalg.inv(terms.mass_matrix())
    expected = terms.h().copy()
    jacobians = []
    for spec in PLANAR4_TASKS:
        task = make_task(model.plant, spec)
        s = task.Evaluate(terms, spec.target, np.zeros(task.dim), np.zeros(task.dim))
        N = dls_nullspace(np.vstack(jacobians), z, M_inv) if jacobians else np.eye(4)
        Lambda = np.linalg.inv(s.J @ M_inv @ s.J.T + z * z * np.eye(s.dim))
        expected += N @ s.J.T @ Lambda @ (s.acceleration_command() - s.Jdot_v)
        jacobians.append(s.J)
    np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    undamped = ExtendedStackOfTasks(model.plant, PLANAR4_TASKS, shaping=shaping)
    assert np.abs(undamped.get_torque_output_port().Eval(_context(undamped, x)) - tau).max() > 1e-6
    with pytest.raises(ConfigError, match="damping"):
        ExtendedStackOfTasks(model.plant, PLANAR4_TASKS, damping=-1.0)


def test_acceleration_shaping_hands_a_dimension_to_the_lower_task(rng):
    """a_A = (0, 1): task B induces no acceleration in A's active z (eq. 4.31), only in y."""
    model = models.load("planar4")
    sot = ExtendedStackOfTasks(
        model.plant, PLANAR4_TASKS, [0.0, 1.0, 1.0, 1.0], shaping="acceleration"
    )
    context = _context(sot, _state(rng, model))
    blocks = coupling_matrix(sot.get_coupling_output_port().Eval(context), (2, 2))
    b_to_a = blocks[1][0]
    assert abs(b_to_a[1]) < 1e-9 * max(1.0, np.abs(b_to_a).max())
    assert abs(b_to_a[0]) > 1e-3
    assert np.allclose(blocks[0][0][0], 0.0, atol=1e-9)  # A's own y is switched off (T ẍ)


def test_autodiff_torque_values_match_float(rng):
    """ToAutoDiffXd gives the float torque values for DynGHC, GHC, the (damped) extended SoT."""
    model = models.load("planar4")
    x = _state(rng, model)
    systems = [
        DynGhcController(model.plant, PLANAR4_TASKS, [[0, 0.5], [0.5, 0]]),
        DynGhcController(model.plant, PLANAR4_TASKS, [[0, 1], [0, 0]], "identity"),
        ExtendedStackOfTasks(model.plant, PLANAR4_TASKS, [1, 0.5, 1, 1], shaping="acceleration"),
        ExtendedStackOfTasks(model.plant, PLANAR4_TASKS, [1, 0.5, 1, 1], damping=0.2),
    ]
    for system in systems:
        tau = system.get_torque_output_port().Eval(_context(system, x))
        ad = system.ToAutoDiffXd()
        context = ad.CreateDefaultContext()
        ad.get_state_input_port().FixValue(context, InitializeAutoDiff(x).reshape(-1))
        values = values_of(ad.get_torque_output_port().Eval(context))
        np.testing.assert_allclose(values, tau, rtol=1e-9, atol=1e-9 * np.abs(tau).max())
    # Activations given on the port as AutoDiffXd (their derivatives kept, not cast to float).
    sot = ExtendedStackOfTasks(model.plant, PLANAR4_TASKS, [1, 1, 1, 1])
    a = np.array([1.0, 0.5, 1.0, 1.0])
    float_context = _context(sot, x)
    sot.get_activations_input_port().FixValue(float_context, a)
    tau = sot.get_torque_output_port().Eval(float_context)
    ad = sot.ToAutoDiffXd()
    context = ad.CreateDefaultContext()
    both = InitializeAutoDiff(np.r_[x, a]).reshape(-1)  # one derivative vector for x and a
    ad.get_state_input_port().FixValue(context, both[: x.size])
    ad.get_activations_input_port().FixValue(context, both[x.size :])
    out = ad.get_torque_output_port().Eval(context)
    np.testing.assert_allclose(values_of(out), tau, rtol=1e-9, atol=1e-9 * np.abs(tau).max())


def test_bad_priorities_and_activations_raise_named_errors():
    """Ψ entries outside [0, 1] and activations outside [0, 1] raise errors naming the port."""
    model = models.load("planar4")
    with pytest.raises(PriorityMatrixError, match=r"Psi\[0, 1\]"):
        DynGhcController(model.plant, PLANAR4_TASKS, [[0, 1.5], [0, 0]])
    controller = DynGhcController(model.plant, PLANAR4_TASKS)
    context = _context(controller, np.r_[model.default_q, np.zeros(4)])
    controller.get_priorities_input_port().FixValue(context, [0, 0, -0.1, 0])
    with pytest.raises(PriorityMatrixError, match="port 'priorities'"):
        controller.get_torque_output_port().Eval(context)
    sot = ExtendedStackOfTasks(model.plant, PLANAR4_TASKS)
    context = _context(sot, np.r_[model.default_q, np.zeros(4)])
    sot.get_activations_input_port().FixValue(context, [1, 1, 2, 1])
    with pytest.raises(ShapingError, match="activations"):
        sot.get_torque_output_port().Eval(context)
    with pytest.raises(ConfigError, match="weighting"):
        DynGhcController(model.plant, PLANAR4_TASKS, weighting="inertia")


@pytest.mark.parametrize("activations, index", [([1, 1, 2, 1], 2), ([1, -0.5, 1, 1], 1)])
def test_bad_activation_is_named_by_index_and_value(activations, index):
    """An activation above 1 or below 0 raises ShapingError with the first bad index and value."""
    model = models.load("planar4")
    sot = ExtendedStackOfTasks(model.plant, PLANAR4_TASKS)
    context = _context(sot, np.r_[model.default_q, np.zeros(4)])
    sot.get_activations_input_port().FixValue(context, activations)
    with pytest.raises(ShapingError) as info:
        sot.get_torque_output_port().Eval(context)
    assert info.value.index == index and info.value.value == activations[index]
    assert f"indices [{index}]" in str(info.value)


@pytest.mark.parametrize("size", [3, 5])
def test_priorities_of_the_wrong_size_are_refused(size):
    """A default Ψ with K² ± 1 entries raises PortSizeError (expected 4, got the size).

    On the port, Drake itself refuses a vector of the wrong size (FixValue).
    """
    from primo.systems.core.errors import PortSizeError

    model = models.load("planar4")
    with pytest.raises(PortSizeError) as info:
        DynGhcController(model.plant, PLANAR4_TASKS, np.zeros(size))
    assert info.value.port == "priorities (default)"
    assert (info.value.expected, info.value.got) == (4, size)


def test_task_spec_is_immutable_and_its_default_gains_critically_damped():
    """TaskSpec is a frozen value (hashable, no assignment); default D = 2 √K (ζ = 1, eq. 2.13)."""
    import dataclasses

    spec = TaskSpec("A", frame="tip")
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.kp = (1.0,)
    assert hash(spec) == hash(TaskSpec("A", frame="tip"))
    (kp,), (kd,) = spec.kp, spec.kd
    assert kd == pytest.approx(2.0 * np.sqrt(kp), rel=1e-15)


def test_task_target_of_the_wrong_size_is_refused():
    """A 2-D position task given a 3-entry target raises ConfigError naming ``A.target``."""
    model = models.load("planar4")
    spec = TaskSpec("A", frame="tip", axes="yz", target=(0.1, 0.2, 0.3))
    with pytest.raises(ConfigError, match="target must have 2 entries, got 3") as info:
        DynGhcController(model.plant, [spec, PLANAR4_TASKS[1]])
    assert info.value.key == "A.target"


def test_task_inertia_rank_rule_compares_with_the_largest_eigenvalue():
    """The rank test of Λ compares λ_min with λ_max (RANK_RTOL), not with another eigenvalue.

    J M⁻¹ Jᵀ = diag(1e-13, 1e-5, 1): λ_min ≤ 1e-9 λ_max, so the pseudoinverse route (App. B)
    drops the 1e-13 direction (√1e-13 < ε = 1e-6): Λ = diag(0, 1e5, 1). The plain inverse would
    give 1e13 there; comparing with the middle eigenvalue (1e-5) would pick it.
    """
    J = np.zeros((3, 4))
    J[[0, 1, 2], [0, 1, 2]] = np.sqrt([1e-13, 1e-5, 1.0])
    Lambda = task_inertia_pinv(J, np.eye(4), np.eye(4))
    np.testing.assert_allclose(Lambda, np.diag([0.0, 1e5, 1.0]), rtol=1e-9, atol=1e-6)
    full = task_inertia_pinv(J[1:], np.eye(4), np.eye(4))  # diag(1e-5, 1): full rank, inverse
    np.testing.assert_allclose(full, np.diag([1e5, 1.0]), rtol=1e-12)


def test_norm_of_a_zero_autodiff_vector_has_zero_derivatives():
    """‖x‖ at x = 0 for AutoDiffXd: value 0 and derivatives 0 (√ would give NaN there)."""
    from primo.systems.numerics.linalg import norm as _norm

    n = _norm(InitializeAutoDiff(np.zeros(3)).reshape(-1))
    assert n.value() == 0.0
    np.testing.assert_array_equal(n.derivatives(), np.zeros(3))
    x = InitializeAutoDiff(np.array([3.0, 0.0, 4.0])).reshape(-1)
    np.testing.assert_allclose(_norm(x).derivatives(), [0.6, 0.0, 0.8], rtol=1e-15)


def test_priority_schedule_is_eq_4_35_and_4_36():
    """α_ij(t) = 0.5 − 0.5 cos(π (t − t1)/(t2 − t1)), α_ji = 1 − α_ij; two pairs at once."""
    Psi0 = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], dtype=float)
    schedule = PrioritySchedule(
        Psi0,
        [PriorityTransition(0, 1, 0.5, 1.5), PriorityTransition(1, 2, 1.0, 3.0)],
    )
    for t in np.linspace(0.0, 3.5, 15):
        Psi = schedule.priorities_at(t)
        s = np.clip((t - 0.5) / 1.0, 0, 1)
        assert Psi[0, 1] == pytest.approx(0.5 - 0.5 * np.cos(np.pi * s), abs=1e-12)
        assert Psi[1, 0] == pytest.approx(1.0 - Psi[0, 1], abs=1e-12)
        assert Psi[1, 2] == pytest.approx(sigmoid_transition(t, 1.0, 3.0), abs=1e-12)
        assert Psi[2, 1] == pytest.approx(1.0 - Psi[1, 2], abs=1e-12)
    with pytest.raises(ConfigError, match="overlapping"):
        PrioritySchedule(Psi0, [PriorityTransition(0, 1, 0, 2), PriorityTransition(0, 1, 1, 3)])
    with pytest.raises(ConfigError, match="pair"):
        PrioritySchedule(np.zeros((2, 2)), [PriorityTransition(0, 1, 0, 1)])


def test_priority_schedule_task_removal_and_linear_ramps():
    """α_ii: 0 → 1 removes a task (no pair); activations ramp linearly; AutoDiff converts."""
    schedule = PrioritySchedule(
        np.zeros((2, 2)),
        [PriorityTransition(1, 1, 1.0, 2.0, 1.0, pair=False)],
        activation_dims=(2, 2),
        ramps=[ActivationRamp(0, 1.0, 3.0, 0.0), ActivationRamp(0, 4.0, 5.0, 0.5)],
    )
    context = schedule.CreateDefaultContext()
    for t, expected in [(0.5, 1.0), (2.0, 0.5), (3.5, 0.0), (4.5, 0.25), (6.0, 0.5)]:
        context.SetTime(t)
        assert schedule.get_activations_output_port().Eval(context)[0] == pytest.approx(expected)
    assert schedule.priorities_at(2.5)[1, 1] == 1.0
    assert schedule.priorities_at(2.5)[0, 0] == 0.0
    ad = schedule.ToAutoDiffXd()
    assert values_of(ad.get_priorities_output_port().Eval(ad.CreateDefaultContext())).size == 4


def test_each_task_kind_builds_its_term_and_default_reference():
    """Position, orientation and posture specs give their task term, dimension and reference.

    The orientation task's reference is a unit quaternion (4 entries, default identity), so at
    the LWR's default posture its error is the rotation vector of R_WEᵀ (R_des = I), computed
    here by scipy from Drake's pose of the ee frame (1e-12).
    """
    from scipy.spatial.transform import Rotation

    from primo.systems.controllers.dynghc.task_spec import make_task
    from primo.systems.controllers.tasks import (
        CartesianOrientationTask,
        CartesianPositionTask,
        PostureTask,
    )

    model = models.load("lwr")
    plant = model.plant
    kind = "".join(["orien", "tation"])  # a string built at run time, as read from YAML
    specs = [
        (TaskSpec("p", frame="ee", axes="xz"), CartesianPositionTask, 2),
        (TaskSpec("o", kind=kind, frame="ee"), CartesianOrientationTask, 3),
        (TaskSpec("q", kind="".join(["pos", "ture"]), joints=(1, 3)), PostureTask, 2),
    ]
    for spec, cls, dim in specs:
        task = make_task(plant, spec)
        assert type(task) is cls and task.dim == dim
    controller = DynGhcController(plant, [s for s, _, _ in specs])
    assert controller.GetInputPort("o.position_desired").size() == 4
    assert controller.GetInputPort("p.position_desired").size() == 2
    x = np.r_[model.default_q, np.zeros(7)]
    context = _context(controller, x)
    error = controller.GetOutputPort("o.error").Eval(context)
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, model.default_q)
    R_WE = (
        plant.CalcRelativeTransform(plant_context, plant.world_frame(), model.frame("ee"))
        .rotation()
        .matrix()
    )
    expected = Rotation.from_matrix(R_WE.T).as_rotvec()
    np.testing.assert_allclose(error, expected, atol=1e-12)


def test_priorities_port_overrides_the_default(rng):
    """A strict Ψ (entries 0 and 1) on the ``priorities`` port = a controller built with it.

    Unconnected, the port leaves the default Ψ (here 0), whose torque differs.
    """
    model = models.load("planar4")
    x = _state(rng, model)
    strict = np.array([[0.0, 0.0], [1.0, 0.0]])
    reference = DynGhcController(model.plant, PLANAR4_TASKS, strict)
    expected = reference.get_torque_output_port().Eval(_context(reference, x))
    controller = DynGhcController(model.plant, PLANAR4_TASKS)  # default Ψ = 0
    context = _context(controller, x)
    unconnected = controller.get_torque_output_port().Eval(context).copy()
    controller.get_priorities_input_port().FixValue(context, strict.reshape(-1))
    tau = controller.get_torque_output_port().Eval(context)
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)
    assert np.abs(unconnected - expected).max() > 1e-3 * np.abs(expected).max()


@pytest.mark.parametrize("weighting", ["identity", "inverse_inertia"])
def test_acceleration_shaped_nullspaces_at_a_rank_deficient_stack(rng, weighting):
    """Acceleration-shaped nullspaces (sec. 4.1.8 in eq. 4.24) at a rank-deficient J_aug.

    J_aug = [J_ee; J_elbow] has rank 5 of 6 rows. N'_i = I − J_augᵀ (J_aug W J_augᵀ)⁺ T_aug
    J_aug W with numpy's pinv (rcond 1e-10), 1e-8. The rank-deficient branch of Λ needs W⁻¹
    (M for W = M⁻¹, I for W = I).
    """
    model = models.load("lwr")
    activations = rng.uniform(0.2, 1.0, 13)
    sot = ExtendedStackOfTasks(
        model.plant, LWR_TASKS, activations, weighting=weighting, shaping="acceleration"
    )
    context = _context(sot, _state(rng, model))
    tick = sot._tick_cache.Eval(context)
    shapings, N = sot._projectors(context, tick)
    J = [s.J for s in tick.states]
    W = np.linalg.inv(tick.M) if weighting == "inverse_inertia" else np.eye(7)
    for i in (1, 2):
        J_aug = np.vstack(J[:i])
        T_aug = np.diag(np.concatenate([np.diag(T) for T in shapings[:i]]))
        expected = np.eye(7) - J_aug.T @ np.linalg.pinv(J_aug @ W @ J_aug.T, rcond=1e-10) @ (
            T_aug @ J_aug @ W
        )
        np.testing.assert_allclose(N[i], expected, rtol=1e-8, atol=1e-8)
    assert np.linalg.matrix_rank(np.vstack(J[:2]), tol=1e-10) == 5


def test_shaping_given_as_a_run_time_string_selects_the_same_law(rng):
    """A shaping name built at run time (as read from YAML) selects the same law as the literal.

    Both laws; they differ at a partial activation.
    """
    model = models.load("planar4")
    x = _state(rng, model)
    torques = {}
    for shaping in ("wrench", "acceleration"):
        for name in (shaping, "".join(list(shaping))):
            sot = ExtendedStackOfTasks(model.plant, PLANAR4_TASKS, [1, 0.5, 1, 1], shaping=name)
            tau = sot.get_torque_output_port().Eval(_context(sot, x))
            if shaping in torques:
                np.testing.assert_array_equal(tau, torques[shaping])
            torques[shaping] = tau
    assert np.abs(torques["wrench"] - torques["acceleration"]).max() > 1e-6


@pytest.mark.parametrize("size", [3, 5])
def test_default_activations_of_the_wrong_size_are_refused(size):
    """H = 4 activations: 3 or 5 given as the default raise PortSizeError (expected 4)."""
    from primo.systems.core.errors import PortSizeError

    model = models.load("planar4")
    with pytest.raises(PortSizeError) as info:
        ExtendedStackOfTasks(model.plant, PLANAR4_TASKS, np.ones(size))
    assert (info.value.expected, info.value.got) == (4, size)


def test_acceleration_shaping_needs_pd_tasks_and_wrench_shaping_does_not():
    """Eq. 4.17 shapes the PD task acceleration: impedance tasks need shaping="wrench".

    Refused with "acceleration" (also a name built at run time), accepted with "wrench".
    """
    model = models.load("planar4")
    impedance = [TaskSpec("A", frame="tip", axes="yz", law="impedance"), PLANAR4_TASKS[1]]
    for shaping in ("acceleration", "".join(["acceler", "ation"])):
        with pytest.raises(ConfigError, match="needs PD tasks"):
            ExtendedStackOfTasks(model.plant, impedance, shaping=shaping)
    ExtendedStackOfTasks(model.plant, impedance, shaping="wrench")


def _float_outputs(controller, context):
    """Every output of a DynGHC controller at ``context`` (torque first), as one vector."""
    ports = [controller.GetOutputPort(controller.get_output_port(k).get_name())
             for k in range(controller.num_output_ports())]  # fmt: skip
    return np.concatenate([np.asarray(port.Eval(context)) for port in ports])


@pytest.mark.parametrize(
    "specs, Psi",
    [
        (LWR_TASKS, [[0, 0, 0], [1, 0, 0], [1, 1, 0]]),  # strict, incl. the rank-2 elbow
        (LWR_TASKS, [[0, 0.2, 0.7], [0.5, 0, 0.3], [1, 0.6, 0]]),  # soft
        (
            [
                TaskSpec("ee", frame="ee", axes="xz", kp=100.0, kd=20.0, law="impedance"),
                TaskSpec("wrist", kind="posture", joints=(4, 5, 6), kp=30.0, kd=8.0),
                TaskSpec("posture", kind="posture", kp=25.0, kd=10.0, law="impedance"),
            ],
            [[0, 0, 0], [1, 0, 0], [1, 1, 0]],
        ),
    ],
)
@pytest.mark.parametrize("weighting", ["inverse_inertia", "identity"])
def test_forest_float_tick_equals_the_drake_call_tick(rng, specs, Psi, weighting):
    """The forest float tick gives every output of the Drake-call float tick (1e-10 relative)."""
    model = models.load("lwr")
    fast = DynGhcController(model.plant, specs, np.asarray(Psi, float), weighting)
    slow = DynGhcController(model.plant, specs, np.asarray(Psi, float), weighting)
    assert fast._forest is not None
    slow._forest = None  # the tick of Drake's calls (ModelTerms), as before the forest
    slow._fused = False  # and not the fused forest torque (tests/test_dynghc_fused.py)
    for _ in range(10):
        x = _state(rng, model)
        reference = rng.uniform(-0.5, 0.5, 3)
        outputs = []
        for controller in (fast, slow):
            context = _context(controller, x)
            if controller.GetInputPort(f"{specs[0].name}.position_desired").size() == 3:
                controller.GetInputPort(f"{specs[0].name}.position_desired").FixValue(
                    context, reference
                )
            controller.GetInputPort(f"{specs[0].name}.velocity_desired").FixValue(
                context, np.full(controller.task_dims[0], 0.1)
            )
            outputs.append(_float_outputs(controller, context))
        scale = np.abs(outputs[1]).max()
        np.testing.assert_allclose(outputs[0], outputs[1], rtol=0, atol=1e-10 * scale)


def test_forest_float_tick_equals_the_autodiff_tick_in_float(rng):
    """The forest float tick's torque equals the AutoDiffXd tick's values (1e-10)."""
    model = models.load("lwr")
    Psi = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], float)
    controller = DynGhcController(model.plant, LWR_TASKS, Psi)
    assert controller._forest is not None
    autodiff = controller.ToAutoDiffXd()
    assert autodiff._forest is None
    for _ in range(5):
        x = _state(rng, model)
        tau = controller.get_torque_output_port().Eval(_context(controller, x))
        context = autodiff.CreateDefaultContext()
        autodiff.get_state_input_port().FixValue(context, InitializeAutoDiff(x).reshape(-1))
        tau_ad = values_of(autodiff.get_torque_output_port().Eval(context))
        np.testing.assert_allclose(tau, tau_ad, rtol=0, atol=1e-10 * np.abs(tau_ad).max())


def test_forest_tick_keeps_the_drake_path_for_orientation_tasks_and_names_bad_inputs(rng):
    """Orientation tasks keep Drake's tick; a NaN reference still names its port."""
    from primo.systems.core.errors import NonFiniteInputError

    model = models.load("lwr")
    specs = [TaskSpec("R", kind="orientation", frame="ee"), TaskSpec("C", kind="posture")]
    assert DynGhcController(model.plant, specs)._forest is None
    controller = DynGhcController(model.plant, LWR_TASKS)
    context = _context(controller, _state(rng, model))
    controller.GetInputPort("B.acceleration_desired").FixValue(context, [0.0, np.nan, 0.0])
    with pytest.raises(NonFiniteInputError, match="B.acceleration_desired"):
        controller.get_torque_output_port().Eval(context)


def test_cholesky_certified_task_inertia_makes_the_eigenvalue_decision(rng):
    """The trace-bound Cholesky route certifies only full-rank G, with the same Λ bit for bit."""
    from primo.systems.controllers.dynghc.task_inertia import (
        RANK_RTOL,
        _inv_spd,
        _well_conditioned_inverse,
    )

    for condition in [1e2, 1e6, 1e8, 5e8, 2e9, 1e12, 1e17]:
        Q, _ = np.linalg.qr(rng.standard_normal((4, 4)))
        G = Q @ np.diag(np.geomspace(1.0, 1.0 / condition, 4)) @ Q.T
        G = 0.5 * (G + G.T)
        inverse = _well_conditioned_inverse(G)
        eigenvalues = np.linalg.eigvalsh(G)
        if inverse is not None:
            assert eigenvalues[0] > RANK_RTOL * eigenvalues[-1]
            np.testing.assert_array_equal(inverse, _inv_spd(G, "G"))
        else:
            assert condition > 1e8  # certified below the bound's margin


@pytest.mark.parametrize("weighted", [True, False])
def test_compiled_single_group_equals_the_lapack_route(rng, weighted):
    """DynGhcTorque's compiled strict-Ψ route equals its LAPACK route (W given) to 1e-10."""
    from primo.systems.controllers.dynghc.fast_torque import DynGhcTorque

    D, dims = 7, (3, 2, 7)
    kernel = DynGhcTorque(dims, D)
    Psi = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], float)
    for _ in range(5):
        A = rng.standard_normal((D, D))
        M = A @ A.T + D * np.eye(D)
        J = rng.standard_normal((sum(dims), D))
        T = rng.standard_normal((D, len(dims)))
        fallbacks = kernel.fallbacks
        if weighted:
            compiled, lapack_route = kernel(Psi, J, T, M=M), kernel(Psi, J, T, W=np.linalg.inv(M))
        else:
            compiled, lapack_route = kernel(Psi, J, T), kernel(Psi, J, T, W=np.eye(D))
        assert kernel.fallbacks == fallbacks
        np.testing.assert_allclose(compiled, lapack_route, rtol=0, atol=1e-10 * np.abs(T).max())


def test_forest_tick_follows_new_references_on_the_same_context(rng):
    """The references cache entry is invalidated by a new FixValue (torque as a fresh context)."""
    model = models.load("lwr")
    controller = DynGhcController(
        model.plant, LWR_TASKS, np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    )
    x = _state(rng, model)
    context = _context(controller, x)
    port = controller.GetInputPort("A.position_desired")
    torque = controller.get_torque_output_port()
    before = np.array(torque.Eval(context))
    target = rng.uniform(-0.5, 0.5, 3)
    port.FixValue(context, target)
    after = np.array(torque.Eval(context))
    fresh = _context(controller, x)
    port.FixValue(fresh, target)
    np.testing.assert_array_equal(after, torque.Eval(fresh))
    assert np.abs(after - before).max() > 1e-6
