"""The soft-priority objectives: the classes, their chain model and the compiled float tick."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable

from primo import models
from primo.systems.controllers.soft.chain_model import (
    CentroidalModel,
    GravityModel,
    centroidal_momentum_matrix,
    gravity_torque_jacobian,
)
from primo.systems.controllers.soft.fast_objectives import FastObjectives
from primo.systems.controllers.soft.mixer import soft_priority_mix
from primo.systems.controllers.soft.objectives import (
    EndEffectorReference,
    ObjectiveParameters,
    ObjectiveTerms,
    limit_barrier,
    make_objectives,
)
from primo.systems.core.errors import ConfigError, ModelError, UnknownNameError
from primo.systems.dynamics.model_terms import ModelTerms

ALL = ["ME", "JM", "LM", "AM", "JALP", "JALD", "JVLP", "JVLD", "EEP", "EED"]


def _setup(name, rng, scale=1.0):
    model = models.load(name)
    plant = model.plant
    context = plant.CreateDefaultContext()
    q = rng.uniform(-scale, scale, plant.num_positions())
    q = np.clip(q, plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits())
    v = rng.normal(size=plant.num_velocities())
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    return model, plant, context, q, v


def _torques(plant, context, names, params, reference=None):
    objectives = make_objectives(plant, names, params)
    tick = ObjectiveTerms(ModelTerms(plant, context), reference)
    return {o.name: o.torque(tick) for o in objectives}


@pytest.mark.parametrize("name", ["planar3", "coman_upper"])
def test_gravity_jacobian_matches_autodiff_of_drake_gravity(name, rng):
    """The closed-form ∂g/∂q equals the AutoDiffXd Jacobian of −τ_g from Drake (1e-10)."""
    for _ in range(3):
        _, plant, context, q, _ = _setup(name, rng)
        H = gravity_torque_jacobian(GravityModel(plant), ModelTerms(plant, context))
        ad = plant.ToAutoDiffXd()
        ad_context = ad.CreateDefaultContext()
        ad.SetPositions(ad_context, InitializeAutoDiff(q).reshape(-1))
        expected = ExtractGradient(-ad.CalcGravityGeneralizedForces(ad_context))
        np.testing.assert_allclose(H, expected, atol=1e-10)
        np.testing.assert_allclose(H, H.T, atol=1e-12)


@pytest.mark.parametrize("name", ["planar3", "coman_upper"])
def test_minimum_effort_is_negative_gradient_of_half_squared_gravity(name, rng):
    """τ_ME = −∂(½‖g‖²)/∂q by central finite differences (step 1e-6, 1e-6 relative)."""
    _, plant, context, q, _ = _setup(name, rng)
    tau = _torques(plant, context, ["ME"], ObjectiveParameters())["ME"]
    fd_context = plant.CreateDefaultContext()

    def half_squared(qq):
        plant.SetPositions(fd_context, qq)
        g = plant.CalcGravityGeneralizedForces(fd_context)
        return 0.5 * g @ g

    h = 1e-6
    grad = np.array(
        [(half_squared(q + h * e) - half_squared(q - h * e)) / (2 * h) for e in np.eye(q.size)]
    )
    np.testing.assert_allclose(tau, -grad, rtol=1e-6, atol=1e-6 * np.abs(grad).max())


def test_gravity_compensation_and_joint_momentum(rng):
    """GC = −τ_g (Drake) and JM = −M q̇ = −∂T/∂q̇ by finite differences of the kinetic energy."""
    _, plant, context, q, v = _setup("coman_upper", rng)
    torques = _torques(plant, context, ["JM"], ObjectiveParameters())
    np.testing.assert_allclose(torques["GC"], -plant.CalcGravityGeneralizedForces(context))
    fd_context = plant.CreateDefaultContext()
    plant.SetPositions(fd_context, q)

    def kinetic(vv):
        plant.SetVelocities(fd_context, vv)
        return plant.CalcKineticEnergy(fd_context)

    h = 1e-6
    momentum = np.array(
        [(kinetic(v + h * e) - kinetic(v - h * e)) / (2 * h) for e in np.eye(v.size)]
    )
    np.testing.assert_allclose(torques["JM"], -momentum, atol=1e-7)


@pytest.mark.parametrize("name", ["planar3", "coman_upper"])
def test_centroidal_matrix_matches_drake_spatial_momentum(name, rng):
    """A q̇ = [k; l] of CalcSpatialMomentumInWorldAboutPoint at the CoM, A_L = m J_com (1e-12)."""
    _, plant, context, _, v = _setup(name, rng)
    model = CentroidalModel(plant)
    A = centroidal_momentum_matrix(model, ModelTerms(plant, context))
    p_WC = plant.CalcCenterOfMassPositionInWorld(context)
    h = plant.CalcSpatialMomentumInWorldAboutPoint(context, p_WC)
    np.testing.assert_allclose(A @ v, np.r_[h.rotational(), h.translational()], atol=1e-12)

    J_com = plant.CalcJacobianCenterOfMassTranslationalVelocity(
        context, JacobianWrtVariable.kV, plant.world_frame(), plant.world_frame()
    )
    np.testing.assert_allclose(A[3:], model.total_mass * J_com, atol=1e-12)


def test_momentum_damping_torques(rng):
    """LM = −A_Lᵀ (A_L q̇) and AM = −A_Kᵀ (A_K q̇) with Drake's momentum (1e-12)."""
    _, plant, context, _, v = _setup("planar3", rng)
    torques = _torques(plant, context, ["LM", "AM"], ObjectiveParameters())
    A = centroidal_momentum_matrix(CentroidalModel(plant), ModelTerms(plant, context))
    h = plant.CalcSpatialMomentumInWorldAboutPoint(
        context, plant.CalcCenterOfMassPositionInWorld(context)
    )
    np.testing.assert_allclose(torques["LM"], -A[3:].T @ h.translational(), atol=1e-12)
    np.testing.assert_allclose(torques["AM"], -A[:3].T @ h.rotational(), atol=1e-12)


def test_limit_barrier_eq_3_3_closed_form():
    """Eq. 3.3: ((x − θ⁻)/(x⁻ − θ⁻))² below θ⁻, −((x − θ⁺)/(x⁺ − θ⁺))² above θ⁺, 0 between."""
    lower, upper = np.full(4, -2.0), np.full(4, 2.0)
    th_lo, th_up = np.full(4, -1.4), np.full(4, 1.4)
    x = np.array([-1.7, 0.3, 1.55, 1.4])
    value, activation = limit_barrier(x, lower, upper, th_lo, th_up)
    np.testing.assert_allclose(value, [0.25, 0.0, -0.0625, 0.0], atol=1e-15)
    np.testing.assert_allclose(activation, [0.25, 0.0, 0.0625, 0.0], atol=1e-15)
    ad = np.array([AutoDiffXd(xi) for xi in x], dtype=object)
    ad_value, _ = limit_barrier(ad, lower, upper, th_lo, th_up)
    np.testing.assert_allclose(ExtractValue(ad_value).reshape(-1), value, atol=1e-15)


def test_joint_limit_objectives_on_planar3():
    """JALP/JALD/JVLP/JVLD equal eq. 3.3 on planar3's limits (margin 0.3 rad, ratio 0.7)."""
    model = models.load("planar3")
    plant = model.plant
    context = plant.CreateDefaultContext()
    q = np.array([5.0, np.pi - 0.1, 0.0])  # joint 1 continuous, joint 2 in its upper zone
    v = np.array([-1.7, 0.5, 1.9])
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    params = ObjectiveParameters(joint_limit_margin=0.3, velocity_threshold_ratio=0.7)
    torques = _torques(plant, context, ["JALP", "JALD", "JVLP", "JVLD"], params)
    r_q = (0.2 / 0.3) ** 2
    np.testing.assert_allclose(torques["JALP"], [0.0, -r_q, 0.0], atol=1e-12)
    np.testing.assert_allclose(torques["JALD"], [0.0, -r_q * 0.5, 0.0], atol=1e-12)
    r1, r3 = (0.3 / 0.6) ** 2, (0.5 / 0.6) ** 2
    np.testing.assert_allclose(torques["JVLP"], [r1, 0.0, -r3], atol=1e-12)
    np.testing.assert_allclose(torques["JVLD"], [r1 * 1.7, 0.0, -r3 * 1.9], atol=1e-12)


def _planar3_tip_jacobian(q):
    """Closed-form yz Jacobian of the planar3 tip (links 1/3 m, absolute angles φ_i)."""
    link, phi = 1.0 / 3.0, np.cumsum(q)
    J = np.zeros((2, 3))
    for j in range(3):
        J[0, j] = -link * np.sum(np.sin(phi[j:]))
        J[1, j] = link * np.sum(np.cos(phi[j:]))
    p = np.array([link * np.sum(np.cos(phi)), link * np.sum(np.sin(phi))])
    return J, p


@pytest.mark.parametrize("mode", ["impedance", "operational_space"])
def test_end_effector_terms_closed_form_planar3(mode, rng):
    """EEP = Jᵀ K x̃, EED = Jᵀ D x̃̇ (impedance) or with Λ = (J M⁻¹ Jᵀ)⁻¹ (OS), closed-form J."""
    _, plant, context, q, v = _setup("planar3", rng)
    params = ObjectiveParameters(ee_frame="tip", ee_axes="yz", ee_kp=2.0, ee_kd=0.5, ee_mode=mode)
    target, v_des = np.array([0.2, 0.4]), np.array([0.1, -0.2])
    reference = EndEffectorReference(target, v_des, np.zeros(2))
    torques = _torques(plant, context, ["EEP", "EED"], params, reference)
    J, p = _planar3_tip_jacobian(q)
    F_p, F_d = 2.0 * (target - p), 0.5 * (v_des - J @ v)
    if mode == "operational_space":
        Lam = np.linalg.inv(J @ np.linalg.inv(plant.CalcMassMatrix(context)) @ J.T)
        F_p, F_d = Lam @ F_p, Lam @ F_d
    np.testing.assert_allclose(torques["EEP"], J.T @ F_p, atol=1e-12)
    np.testing.assert_allclose(torques["EED"], J.T @ F_d, atol=1e-12)


def test_end_effector_saturation_bounds_the_pull(rng):
    """With ee_saturation d the EEP force is K d x̃/‖x̃‖ beyond d and unchanged within d."""
    _, plant, context, q, _ = _setup("planar3", rng)
    J, p = _planar3_tip_jacobian(q)
    far = p + np.array([0.3, -0.4])  # 0.5 m away
    params = ObjectiveParameters(ee_frame="tip", ee_axes="yz", ee_kp=4.0, ee_saturation=0.05)
    reference = EndEffectorReference(far, np.zeros(2), np.zeros(2))
    tau = _torques(plant, context, ["EEP"], params, reference)["EEP"]
    np.testing.assert_allclose(tau, J.T @ (4.0 * 0.05 * np.array([0.6, -0.8])), atol=1e-12)
    near = EndEffectorReference(p + np.array([0.01, 0.02]), np.zeros(2), np.zeros(2))
    tau = _torques(plant, context, ["EEP"], params, near)["EEP"]
    np.testing.assert_allclose(tau, J.T @ (4.0 * np.array([0.01, 0.02])), atol=1e-12)


def test_objectives_on_autodiff_plant_give_float_values(rng):
    """Every objective evaluated on the AutoDiffXd plant gives the float values (1e-12)."""
    _, plant, context, q, v = _setup("planar3", rng)
    params = ObjectiveParameters(ee_frame="tip", ee_axes="yz")
    reference = EndEffectorReference(np.array([0.3, 0.2]), np.zeros(2), np.zeros(2))
    floats = _torques(plant, context, ALL, params, reference)
    ad = plant.ToAutoDiffXd()
    ad_context = ad.CreateDefaultContext()
    ad.SetPositionsAndVelocities(ad_context, InitializeAutoDiff(np.r_[q, v]).reshape(-1))
    ad_reference = EndEffectorReference(
        *[
            np.array([AutoDiffXd(x) for x in a], dtype=object)
            for a in (reference.position, reference.velocity, reference.acceleration)
        ]
    )
    ads = _torques(ad, ad_context, ALL, params, ad_reference)
    for name, value in floats.items():
        np.testing.assert_allclose(ExtractValue(ads[name]).reshape(-1), value, atol=1e-12)


def test_bad_objective_configuration_raises():
    """Unknown objective names or EE frames, repeats and bad parameters raise clear errors."""
    plant = models.load("planar3").plant
    with pytest.raises(UnknownNameError, match="objective 'XX'"):
        make_objectives(plant, ["XX"], ObjectiveParameters())
    with pytest.raises(ConfigError, match="listed twice"):
        make_objectives(plant, ["JM", "JM"], ObjectiveParameters())
    with pytest.raises(UnknownNameError, match="frame 'nope'"):
        make_objectives(plant, ["EEP"], ObjectiveParameters(ee_frame="nope"))
    with pytest.raises(ConfigError, match="velocity_threshold_ratio"):
        make_objectives(plant, ["JVLP"], ObjectiveParameters(velocity_threshold_ratio=1.5))
    with pytest.raises(UnknownNameError, match="ee_mode"):
        make_objectives(plant, ["EEP"], ObjectiveParameters(ee_frame="tip", ee_mode="x"))


# ----------------------------------------------------------------------------------------------
# The compiled float tick on the kinematic forest (FastObjectives)
# ----------------------------------------------------------------------------------------------
def _fast_setup(name):
    model = models.load(name)
    frame = "tip" if name == "planar3" else "ee"
    axes = "yz" if name == "planar3" else "xyz"
    params = ObjectiveParameters(
        ee_frame=model.frame(frame).name(),
        ee_axes=axes,
        ee_kp=2.0,
        ee_kd=1.5,
        ee_saturation=0.05,
        me_gain=0.3,
        jm_gain=4.0,
    )
    return model, params, FastObjectives(model.plant, ALL, params)


@pytest.mark.parametrize("name", ["planar3", "coman_upper"])
def test_fast_kernel_equals_objective_classes(name, rng):
    """FastObjectives gives the classes' weighted torques and Σλ‖τ‖ (1e-10), limit zones too."""
    model, params, fast_objectives = _fast_setup(name)
    plant = model.plant
    context = plant.CreateDefaultContext()
    objectives = make_objectives(plant, ALL, params)
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    m = len(params.ee_axes)
    for trial in range(12):
        q = np.clip(rng.uniform(-2, 2, plant.num_positions()), lower + 0.01, upper - 0.01)
        if trial % 2:  # inside the JAL zones (finite limits only) and the JVL bands
            q = np.where(np.isfinite(lower), lower + rng.uniform(0.01, 0.25, q.size), q)
        v = rng.normal(0.0, 1.6, plant.num_velocities())
        plant.SetPositionsAndVelocities(context, np.r_[q, v])
        reference = EndEffectorReference(*(rng.normal(0, 0.3, m) for _ in range(3)))
        lam = rng.uniform(0.1, 3.0, len(ALL))
        tick = ObjectiveTerms(ModelTerms(plant, context), reference)
        expected = soft_priority_mix(lam, [o.torque(tick) for o in objectives])
        actual = fast_objectives.evaluate(np.r_[q, v], lam, reference)
        for a, b in zip(actual, expected):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("objective", ALL)
def test_fast_kernel_with_one_objective_equals_its_class(objective, rng):
    """Each objective alone: the kernel's weighted torque equals the class's (1e-10).

    The kernel computes M q̇ or the momenta only when an objective needs them (coman_upper).
    """
    model, params, _ = _fast_setup("coman_upper")
    plant = model.plant
    context = plant.CreateDefaultContext()
    fast = FastObjectives(plant, [objective], params)
    terms = make_objectives(plant, [objective], params)  # [GC, the objective]
    m = len(params.ee_axes)
    for _ in range(3):
        q = model.default_q + rng.uniform(-0.3, 0.3, plant.num_positions())
        v = rng.normal(0.0, 1.0, plant.num_velocities())
        plant.SetPositionsAndVelocities(context, np.r_[q, v])
        reference = EndEffectorReference(*(rng.normal(0, 0.3, m) for _ in range(3)))
        lam = np.array([rng.uniform(0.5, 2.0)])
        tick = ObjectiveTerms(ModelTerms(plant, context), reference)
        expected = soft_priority_mix(lam, [t.torque(tick) for t in terms])
        for a, b in zip(fast.evaluate(np.r_[q, v], lam, reference), expected):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("name", ["planar3", "coman_upper", "lwr", "chain"])
def test_fast_kernel_kinematics_mass_matrix_gravity_match_drake(name, rng, chain_plant):
    """The kernel's M q̇ (JM), g (GC) and EE point equal Drake's (1e-10 / 1e-12)."""
    plant = chain_plant if name == "chain" else models.load(name).plant
    frame = (
        plant.GetFrameByName("tip")
        if name == "planar3"
        else plant.get_body(BodyIndex(plant.num_bodies() - 1)).body_frame()
    )
    params = ObjectiveParameters(ee_frame=frame.name(), ee_point=[0.1, -0.2, 0.3], ee_kp=1.0)
    kernel = FastObjectives(plant, ["JM", "EEP"], params)
    context = plant.CreateDefaultContext()
    nv = plant.num_velocities()
    for _ in range(4):
        x = np.r_[rng.uniform(-1.0, 1.0, nv), rng.normal(size=nv)]
        plant.SetPositionsAndVelocities(context, x)
        p_WP = plant.CalcPointsPositions(context, frame, [0.1, -0.2, 0.3], plant.world_frame())
        J = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, frame, [0.1, -0.2, 0.3], plant.world_frame(),
            plant.world_frame(),
        )  # fmt: skip
        reference = EndEffectorReference(np.zeros(3), np.zeros(3), None)
        _, weighted, _ = kernel.evaluate(x, [1.0, 1.0], reference)
        np.testing.assert_allclose(weighted[2], J.T @ -p_WP.reshape(-1), atol=1e-12)
        np.testing.assert_allclose(
            weighted[0], -plant.CalcGravityGeneralizedForces(context), atol=1e-10
        )
        np.testing.assert_allclose(weighted[1], -plant.CalcMassMatrix(context) @ x[nv:], atol=1e-10)


@pytest.mark.parametrize("name", ["coman_upper", "chain"])
def test_fast_kernel_gravity_terms_in_any_direction(name, rng, chain_plant):
    """GC and ME of the kernel = Drake's −τ_g and the ME class, gravity off the z axis.

    Gravity with all three components (1e-10); LM, AM and JM along.
    A z-only gravity hides which component of the weighted COM a term reads.
    """
    plant = chain_plant if name == "chain" else models.load(name).plant
    gravity = plant.gravity_field().gravity_vector().copy()
    names = ["ME", "JM", "LM", "AM"]
    try:
        plant.mutable_gravity_field().set_gravity_vector([1.5, -2.0, -9.0])
        kernel = FastObjectives(plant, names, ObjectiveParameters())
        terms = make_objectives(plant, names, ObjectiveParameters())
        context = plant.CreateDefaultContext()
        nv = plant.num_velocities()
        for _ in range(3):
            x = np.r_[rng.uniform(-1.0, 1.0, nv), rng.normal(size=nv)]
            plant.SetPositionsAndVelocities(context, x)
            lam = rng.uniform(0.5, 2.0, len(names))
            _, weighted, _ = kernel.evaluate(x, lam)
            np.testing.assert_allclose(
                weighted[0], -plant.CalcGravityGeneralizedForces(context), atol=1e-10
            )
            tick = ObjectiveTerms(ModelTerms(plant, context), None)
            _, expected, _ = soft_priority_mix(lam, [t.torque(tick) for t in terms])
            np.testing.assert_allclose(weighted, expected, rtol=1e-10, atol=1e-10)
    finally:
        plant.mutable_gravity_field().set_gravity_vector(gravity)


def test_objective_parameters_refuse_negative_or_nan_gains():
    """me_gain < 0 or NaN is refused by name (a negative gain would push away)."""
    for bad in (-0.5, float("nan")):
        with pytest.raises(ConfigError, match="me_gain"):
            ObjectiveParameters(me_gain=bad).validate()


def test_default_ee_point_is_the_frame_origin(rng):
    """An empty ee_point means the EE frame's origin: the same torques as (0, 0, 0).

    On coman_upper's 3-D ee task (an offset along any frame axis would move the point).
    """
    _, plant, context, _, _ = _setup("coman_upper", rng, scale=0.3)
    reference = EndEffectorReference(np.array([0.3, -0.2, 0.4]), np.zeros(3), np.zeros(3))
    torques = [
        _torques(plant, context, ["EEP"], ObjectiveParameters(ee_frame="ee", **point), reference)
        for point in ({"ee_point": []}, {"ee_point": [0.0, 0.0, 0.0]}, {"ee_point": [-1.0, 0, 0]})
    ]
    assert np.abs(torques[0]["EEP"]).max() > 1e-3
    np.testing.assert_array_equal(torques[0]["EEP"], torques[1]["EEP"])
    assert np.abs(torques[0]["EEP"] - torques[2]["EEP"]).max() > 1e-3  # an offset matters


def test_me_and_jm_gains_scale_their_torques(rng):
    """me_gain and jm_gain scale τ_ME and τ_JM linearly (the classes, 1e-12)."""
    _, plant, context, _, _ = _setup("planar3", rng)
    base = _torques(plant, context, ["ME", "JM"], ObjectiveParameters())
    scaled = _torques(plant, context, ["ME", "JM"], ObjectiveParameters(me_gain=0.25, jm_gain=4.0))
    np.testing.assert_allclose(scaled["ME"], 0.25 * base["ME"], atol=1e-12)
    np.testing.assert_allclose(scaled["JM"], 4.0 * base["JM"], atol=1e-12)
    with pytest.raises(ConfigError, match="jm_gain"):
        make_objectives(plant, ["JM"], ObjectiveParameters(jm_gain=-1.0))


def test_fast_kernel_rejects_unsupported_settings():
    """Operational-space EE terms or feedforward are refused (the classes handle them)."""
    plant = models.load("planar3").plant
    with pytest.raises(ModelError, match="impedance"):
        FastObjectives(plant, ["EEP"], ObjectiveParameters(ee_mode="operational_space"))
    with pytest.raises(ModelError, match="impedance"):
        FastObjectives(plant, ["EEP"], ObjectiveParameters(ee_feedforward=True))
