"""The soft-priority controller (eq. 2.30), the policy selector (eqs. 3.7–3.9), the DMP force."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from primo import models
from primo.systems.controllers.soft.mixer import (
    NegativePriorityError,
    PolicySelector,
    PolicySelector_,
    SoftPriorityController,
    SoftPriorityController_,
)
from primo.systems.controllers.soft.objectives import (
    EndEffectorReference,
    ObjectiveParameters,
    ObjectiveTerms,
    make_objectives,
)
from primo.systems.core.errors import NonFiniteInputError, PortSizeError, UnknownNameError
from primo.systems.core.ports import FixInput
from primo.systems.dynamics.model_terms import ModelTerms
from primo.systems.sources.disturbances import Dmp1D, DmpForceSource

NAMES = ["ME", "JM", "LM", "AM", "JALP", "JALD", "JVLP", "EEP", "EED"]
LAMBDA = [0.2, 0.5, 0.5, 1.5, 10.0, 0.5, 15.0, 30.0, 5.0]
PARAMS = ObjectiveParameters(ee_frame="tip", ee_axes="yz", ee_kp=3.0, ee_kd=1.5)


def _controller():
    plant = models.load("planar3").plant
    return plant, SoftPriorityController(plant, NAMES, LAMBDA, PARAMS)


def _fix(controller, context, x, lam, target=(0.3, 0.2), v_des=(0.05, -0.1)):
    FixInput(controller.get_state_input_port(), context, x)
    if lam is not None:
        FixInput(controller.get_priorities_input_port(), context, lam)
    FixInput(controller.GetInputPort("ee_position_desired"), context, target)
    FixInput(controller.GetInputPort("ee_velocity_desired"), context, v_des)
    FixInput(controller.GetInputPort("ee_acceleration_desired"), context, np.zeros(2))


def _state(rng):
    return np.r_[rng.uniform(-2.5, 2.5, 3), rng.uniform(-1.9, 1.9, 3)]


def test_mixer_equals_weighted_sum_of_independent_objectives(rng):
    """Torque = g + Σ λ_i τ_i (eq. 2.30) with τ_i from separately built objectives (1e-12)."""
    plant, controller = _controller()
    context = controller.CreateDefaultContext()
    plant_context = plant.CreateDefaultContext()
    objectives = make_objectives(plant, NAMES, PARAMS)
    for _ in range(5):
        x, lam = _state(rng), rng.uniform(0.0, 20.0, len(NAMES))
        _fix(controller, context, x, lam)
        plant.SetPositionsAndVelocities(plant_context, x)
        reference = EndEffectorReference(np.array([0.3, 0.2]), np.array([0.05, -0.1]), np.zeros(2))
        tick = ObjectiveTerms(ModelTerms(plant, plant_context), reference)
        taus = [o.torque(tick) for o in objectives]
        expected = taus[0] + sum(l_i * t_i for l_i, t_i in zip(lam, taus[1:]))
        np.testing.assert_allclose(
            controller.get_torque_output_port().Eval(context), expected, atol=1e-12
        )
        weighted = controller.get_weighted_torques_output_port().Eval(context).reshape(-1, 3)
        np.testing.assert_allclose(weighted[0], taus[0], atol=1e-12)
        for i, (l_i, t_i) in enumerate(zip(lam, taus[1:])):
            np.testing.assert_allclose(weighted[i + 1], l_i * t_i, atol=1e-12)
        regularization = controller.get_regularization_output_port().Eval(context)[0]
        expected_reg = sum(l_i * np.linalg.norm(t_i) for l_i, t_i in zip(lam, taus[1:]))
        assert regularization == pytest.approx(expected_reg, abs=1e-12)
    assert controller.objective_names() == ["GC", *NAMES]


def test_unconnected_priorities_use_the_default(rng):
    """With the priorities port unconnected the configured default λ is used."""
    _, controller = _controller()
    x = _state(rng)
    default_context, fixed_context = (
        controller.CreateDefaultContext(),
        controller.CreateDefaultContext(),
    )
    _fix(controller, default_context, x, None)
    _fix(controller, fixed_context, x, LAMBDA)
    np.testing.assert_array_equal(
        controller.get_torque_output_port().Eval(default_context),
        controller.get_torque_output_port().Eval(fixed_context),
    )


def test_autodiff_conversion_same_values_and_exact_derivatives(rng):
    """ToAutoDiffXd() gives the float torque (1e-12) and ∂τ/∂x matching central differences."""
    _, controller = _controller()
    ad = controller.ToAutoDiffXd()
    assert isinstance(ad, SoftPriorityController_[AutoDiffXd])
    context, ad_context = controller.CreateDefaultContext(), ad.CreateDefaultContext()
    x = np.array([0.3, 1.2, -0.7, 0.2, -0.4, 0.6])  # away from barrier thresholds
    _fix(controller, context, x, LAMBDA)
    ad.get_state_input_port().FixValue(ad_context, InitializeAutoDiff(x).reshape(-1))
    for name, value in (
        ("priorities", LAMBDA),
        ("ee_position_desired", [0.3, 0.2]),
        ("ee_velocity_desired", [0.05, -0.1]),
        ("ee_acceleration_desired", [0, 0]),
    ):
        ad.GetInputPort(name).FixValue(ad_context, [AutoDiffXd(v) for v in value])
    tau_ad = ad.get_torque_output_port().Eval(ad_context)
    tau = controller.get_torque_output_port().Eval(context)
    np.testing.assert_allclose(ExtractValue(tau_ad).reshape(-1), tau, atol=1e-12)
    h, fd = 1e-6, []
    for e in np.eye(6):
        _fix(controller, context, x + h * e, LAMBDA)
        plus = controller.get_torque_output_port().Eval(context).copy()
        _fix(controller, context, x - h * e, LAMBDA)
        fd.append((plus - controller.get_torque_output_port().Eval(context)) / (2 * h))
    np.testing.assert_allclose(ExtractGradient(tau_ad), np.array(fd).T, atol=1e-5)


def test_bad_priorities_and_names_raise_before_simulation():
    """Wrong-length or negative default λ and unknown objective names raise at construction."""
    plant = models.load("planar3").plant
    with pytest.raises(PortSizeError, match="expected a vector of size 9, got 2"):
        SoftPriorityController(plant, NAMES, [1.0, 2.0], PARAMS)
    with pytest.raises(NegativePriorityError, match=r"indices \[1\]"):
        SoftPriorityController(plant, ["JM", "ME"], [1.0, -0.1])
    with pytest.raises(UnknownNameError, match="objective 'GC'"):
        SoftPriorityController(plant, ["GC"], [1.0])
    builder = DiagramBuilder()
    controller = builder.AddSystem(SoftPriorityController(plant, ["JM"], [1.0]))
    source = builder.AddSystem(ConstantVectorSource(np.ones(2)))
    from primo.systems.core.ports import Connect

    with pytest.raises(PortSizeError, match="priorities"):
        Connect(builder, source.get_output_port(), controller.get_priorities_input_port())


def test_negative_or_nan_priority_at_run_time_raises(rng):
    """A negative λ on the port raises NegativePriorityError; a NaN raises NonFiniteInputError."""
    _, controller = _controller()
    context = controller.CreateDefaultContext()
    lam = np.array(LAMBDA)
    lam[3] = -1.0
    _fix(controller, context, _state(rng), None)
    controller.get_priorities_input_port().FixValue(context, lam)
    with pytest.raises(NegativePriorityError, match=r"soft_priority.*'priorities'.*\[3\]"):
        controller.get_torque_output_port().Eval(context)
    lam[3] = np.nan
    controller.get_priorities_input_port().FixValue(context, lam)
    with pytest.raises(NonFiniteInputError, match="priorities"):
        controller.get_torque_output_port().Eval(context)


def test_policy_selector_hard_and_sigmoid_blends():
    """Eq. 3.8 jumps at t*; eq. 3.9 is λ_A + σ (λ_B − λ_A), σ = 1/(1 + e^(−k (t − t*)))."""
    lam_a, lam_b = np.array([1.0, 0.0, 5.0]), np.array([0.0, 3.0, 5.0])
    hard = PolicySelector(lam_a, [(1.0, lam_b), (2.0, lam_a)], "hard")
    soft = PolicySelector(lam_a, [(1.0, lam_b), (2.0, lam_a)], "sigmoid", 20.0)
    for t in (0.0, 0.999, 1.0, 1.5, 1.999, 2.0, 3.0):
        expected_hard = lam_b if 1.0 <= t < 2.0 else lam_a
        np.testing.assert_allclose(hard.priorities_at(t), expected_hard, atol=1e-15)
        s1, s2 = 1 / (1 + np.exp(-20 * (t - 1))), 1 / (1 + np.exp(-20 * (t - 2)))
        expected = lam_a + s1 * (lam_b - lam_a) + s2 * (lam_a - lam_b)
        np.testing.assert_allclose(soft.priorities_at(t), expected, atol=1e-14)
    context = soft.CreateDefaultContext()
    context.SetTime(1.0)
    np.testing.assert_allclose(
        soft.get_priorities_output_port().Eval(context), 0.5 * (lam_a + lam_b), atol=1e-12
    )
    ad = soft.ToAutoDiffXd()
    assert isinstance(ad, PolicySelector_[AutoDiffXd])


def test_policy_selector_rejects_bad_configuration():
    """Unknown blend, k ≤ 0, unsorted times, wrong sizes or negative sets raise."""
    from primo.systems.core.errors import ConfigError

    with pytest.raises(ConfigError, match="blend"):
        PolicySelector([1.0], [], "linear")
    with pytest.raises(ConfigError, match="slope"):
        PolicySelector([1.0], [], "sigmoid", 0.0)
    with pytest.raises(ConfigError, match="increasing"):
        PolicySelector([1.0], [(2.0, [1.0]), (1.0, [2.0])])
    with pytest.raises(PortSizeError):
        PolicySelector([1.0, 2.0], [(1.0, [1.0])])
    with pytest.raises(NegativePriorityError):
        PolicySelector([1.0], [(1.0, [-1.0])])


def test_dmp_converges_to_goal_and_force_source_statistics():
    """A DMP without forcing converges to g; the DMP force averages mean_force, zero outside."""
    t, y = Dmp1D(np.zeros(5), 0.2, -0.7, 1.0).rollout(1e-3)
    assert y[0] == 0.2 and abs(y[-1] + 0.7) < 1e-2
    plant = models.load("coman_upper").plant
    source = DmpForceSource(plant, "r_forearm_com", mean_force=10.0, t_start=1.0, t_end=2.0, seed=7)
    grid, forces = source.samples()
    assert np.trapezoid(np.linalg.norm(forces, axis=1), grid) == pytest.approx(10.0, rel=1e-9)
    np.testing.assert_array_equal(source.force_at(0.99), np.zeros(3))
    np.testing.assert_array_equal(source.force_at(2.0), np.zeros(3))
    again = DmpForceSource(plant, "r_forearm_com", t_start=1.0, t_end=2.0, seed=7)
    np.testing.assert_array_equal(again.samples()[1], forces)
    other = DmpForceSource(plant, "r_forearm_com", t_start=1.0, t_end=2.0, seed=8)
    assert np.abs(other.samples()[1] - forces).max() > 0.1
    context = source.CreateDefaultContext()
    context.SetTime(1.5)
    (applied,) = source.GetOutputPort("spatial_forces").Eval(context)
    assert plant.get_body(applied.body_index).name() == "RElb"
    np.testing.assert_allclose(applied.F_Bq_W.translational(), source.force_at(1.5))


def test_policy_selector_through_three_distinct_policies():
    """A → B → C (no return to A, so no term cancels): eq. 3.8 steps and eq. 3.9 sums."""
    lam_a, lam_b, lam_c = np.array([1.0, 0.0]), np.array([0.0, 3.0]), np.array([2.0, 1.0])
    switches = [(1.0, lam_b), (2.0, lam_c)]
    hard = PolicySelector(lam_a, switches, "hard")
    soft = PolicySelector(lam_a, switches, "sigmoid", 20.0)
    for t in (0.0, 0.5, 1.0, 1.5, 2.0, 3.0):
        expected_hard = lam_a if t < 1.0 else (lam_b if t < 2.0 else lam_c)
        np.testing.assert_allclose(hard.priorities_at(t), expected_hard, atol=1e-15)
        s1, s2 = 1 / (1 + np.exp(-20 * (t - 1))), 1 / (1 + np.exp(-20 * (t - 2)))
        expected = lam_a + s1 * (lam_b - lam_a) + s2 * (lam_c - lam_b)
        np.testing.assert_allclose(soft.priorities_at(t), expected, atol=1e-14)


def test_sigmoid_is_finite_and_exact_far_from_the_switch():
    """σ at k (t − t*) = ±800 (e^800 overflows a float): 1 and 0, never NaN; 1/2 at t*.

    For float and AutoDiffXd t.
    """
    from primo.systems.controllers.soft.mixer import sigmoid

    assert sigmoid(0.0, -8.0, 100.0) == pytest.approx(1.0, abs=1e-300)
    assert sigmoid(0.0, 8.0, 100.0) == pytest.approx(0.0, abs=1e-300)
    assert sigmoid(2.0, 2.0, 100.0) == 0.5
    t = AutoDiffXd(0.0, np.ones(1))
    for t_star, value in ((-8.0, 1.0), (8.0, 0.0)):
        s = sigmoid(t, t_star, 100.0)
        assert s.value() == pytest.approx(value, abs=1e-300) and np.isfinite(s.derivatives()).all()


def test_autodiff_mix_regularization_equals_float_with_exact_derivatives(rng):
    """Σ_i λ_i ‖τ_i‖ for AutoDiffXd torques: the float value and exact derivatives (1e-12).

    d/dx = Σ λ_i τ_iᵀ (dτ_i/dx)/‖τ_i‖ (a closed form); GC is not in the sum.
    """
    from primo.systems.controllers.soft.mixer import soft_priority_mix

    lam = np.array([0.5, 2.0])
    taus = [rng.normal(size=3) for _ in range(3)]  # GC, τ_1, τ_2
    dtaus = [rng.normal(size=(3, 2)) for _ in range(3)]  # two derivative directions
    ad = [np.array([AutoDiffXd(v, d) for v, d in zip(tau, dtau)]) for tau, dtau in zip(taus, dtaus)]
    total, _, reg = soft_priority_mix(lam, ad)
    _, _, reg_float = soft_priority_mix(lam, taus)
    assert reg.value() == pytest.approx(reg_float, rel=1e-12)
    expected = sum(
        w * (tau @ dtau) / np.linalg.norm(tau) for w, tau, dtau in zip(lam, taus[1:], dtaus[1:])
    )
    np.testing.assert_allclose(reg.derivatives(), expected, rtol=1e-12)
    np.testing.assert_allclose(
        [x.value() for x in total], taus[0] + lam[0] * taus[1] + lam[1] * taus[2], rtol=1e-12
    )


def test_controller_falls_back_to_the_classes_where_the_kernel_refuses(rng):
    """Where the compiled kernel refuses (operational-space EE terms) the classes take over.

    The controller builds and its torque is the classes' g + Σ λ_i τ_i (1e-12).
    """
    plant = models.load("planar3").plant
    params = ObjectiveParameters(
        ee_frame="tip", ee_axes="yz", ee_kp=3.0, ee_kd=1.5, ee_mode="operational_space"
    )
    controller = SoftPriorityController(plant, NAMES, LAMBDA, params)
    context = controller.CreateDefaultContext()
    x = _state(rng)
    _fix(controller, context, x, None)
    tau = controller.get_torque_output_port().Eval(context)
    plant_context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(plant_context, x)
    reference = EndEffectorReference(np.array([0.3, 0.2]), np.array([0.05, -0.1]), np.zeros(2))
    tick = ObjectiveTerms(ModelTerms(plant, plant_context), reference)
    torques = [o.torque(tick) for o in make_objectives(plant, NAMES, params)]
    expected = torques[0] + sum(w * t for w, t in zip(LAMBDA, torques[1:]))
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "name, frame, axes", [("planar3", "tip", "yz"), ("coman_upper", "ee", "xyz")]
)
def test_scenario_models_use_the_compiled_kernel(name, frame, axes, rng):
    """The soft-priority scenarios' models take the compiled tick on the kinematic forest.

    (A forest refusal would fall back to the classes silently, several times slower.) The
    float controller's torque equals the classes' g + Σ λ_i τ_i (1e-10).
    """
    model = models.load(name)
    plant = model.plant
    params = ObjectiveParameters(ee_frame=model.frame(frame).name(), ee_axes=axes)
    controller = SoftPriorityController(plant, NAMES, LAMBDA, params)
    assert controller.uses_fast_kernel()
    context = controller.CreateDefaultContext()
    nv = plant.num_velocities()
    x = np.r_[model.default_q + rng.uniform(-0.3, 0.3, nv), rng.normal(size=nv)]
    m = len(axes)
    reference = EndEffectorReference(*(rng.normal(0.0, 0.3, m) for _ in range(2)), np.zeros(m))
    FixInput(controller.get_state_input_port(), context, x)
    for port, value in zip(("position", "velocity", "acceleration"), vars(reference).values()):
        FixInput(controller.GetInputPort(f"ee_{port}_desired"), context, value)
    tau = controller.get_torque_output_port().Eval(context)
    plant_context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(plant_context, x)
    tick = ObjectiveTerms(ModelTerms(plant, plant_context), reference)
    torques = [o.torque(tick) for o in make_objectives(plant, NAMES, params)]
    expected = torques[0] + sum(w * t for w, t in zip(LAMBDA, torques[1:]))
    np.testing.assert_allclose(tau, expected, rtol=1e-10, atol=1e-10)


def test_zero_priorities_are_allowed_on_the_port(rng):
    """λ_i = 0 switches an objective off (≥ 0 is the rule): the torque is then GC alone."""
    plant, controller = _controller()
    context = controller.CreateDefaultContext()
    x = _state(rng)
    _fix(controller, context, x, np.zeros(len(LAMBDA)))
    tau = controller.get_torque_output_port().Eval(context)
    plant_context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(plant_context, x)
    gravity = -plant.CalcGravityGeneralizedForces(plant_context)  # GC: τ = g(q)
    np.testing.assert_allclose(tau, gravity, rtol=1e-12, atol=1e-12)


def test_sigmoid_steepness_rule_and_default():
    """K > 0 (eq. 3.9): 0.5 accepted, 0 refused; the default k = 60 [1/s] gives a 73 ms rise.

    σ = 0.9 at t* + ln 9 / 60 (the 10–90 % rise takes 2 ln 9 / 60 ≈ 73 ms).
    """
    lam_a, lam_b = np.array([0.0]), np.array([1.0])
    PolicySelector(lam_a, [(1.0, lam_b)], "sigmoid", 0.5)
    with pytest.raises(Exception, match="k"):
        PolicySelector(lam_a, [(1.0, lam_b)], "sigmoid", 0.0)
    default = PolicySelector(lam_a, [(1.0, lam_b)], "sigmoid")
    assert default.priorities_at(1.0 + np.log(9.0) / 60.0)[0] == pytest.approx(0.9, rel=1e-12)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
def test_overflowing_priorities_raise_instead_of_nan_torques(rng):
    """λ = 1e308 (finite, allowed) overflows the weighted sum: an error, not inf/NaN torques.

    NonFiniteOutputError on 'torque', from the compiled tick.
    """
    from primo.systems.core.errors import NonFiniteOutputError

    _, controller = _controller()
    context = controller.CreateDefaultContext()
    _fix(controller, context, _state(rng), np.full(len(LAMBDA), 1e308))
    with pytest.raises(NonFiniteOutputError, match="torque"):
        controller.get_torque_output_port().Eval(context)
