"""Tests of PIDC (eqs. 2.49, 2.51, 5.7, 5.16–5.17), SoT (eq. 2.41) and the estimator."""

import logging

import numpy as np
import pytest
from conftest import anymal_feet_pidc_config, hand_pidc_inputs
from pydrake.multibody.tree import JacobianWrtVariable

from primo import models
from primo.systems.controllers.pidc.config import Contact, PidcConfig, object_model_vector
from primo.systems.controllers.pidc.contact import ContactError, drake_to_thesis_rows
from primo.systems.controllers.pidc.contact_forces import (
    centroid_contact_forces,
    friction_cone_margins,
)
from primo.systems.controllers.pidc.contact_nullspace import ContactNullspace
from primo.systems.controllers.pidc.contact_set import ContactPoint, ContactSet
from primo.systems.controllers.pidc.controller import (
    ProjectedInverseDynamicsController,
    StackOfTasksContactController,
)
from primo.systems.controllers.pidc.object_dynamics import (
    ObjectModelError,
    object_impedance,
    object_jacobian,
    object_jacobian_bias,
)
from primo.systems.controllers.pidc.pidc_projection import PidcProjection
from primo.systems.core.errors import ConfigError, NonFiniteInputError, UnknownNameError
from primo.systems.dynamics.model_terms import ModelTerms
from primo.systems.monitors.estimators import ObjectStateEstimator, fit_rigid_transform

TIPS = tuple(f"arm{i}.fingertip" for i in range(4))


@pytest.fixture(scope="module")
def lwr():
    """The lwr model."""
    return models.load("lwr")


@pytest.fixture(scope="module")
def hand():
    """The lwr_hand model (box)."""
    return models.load("lwr_hand")


def _fix(system, context, values):
    for name, value in values.items():
        system.GetInputPort(name).FixValue(context, np.atleast_1d(np.asarray(value, float)))


def _lwr_config(**kw):
    base = dict(
        contacts=(Contact("ee", "normal", (0.0, 0.0, 1.0)),),
        motion="joint",
        kp=(100.0,),
        kd=(20.0,),
    )
    base.update(kw)
    return PidcConfig(**base)


def _hand_config(**kw):
    base = dict(
        contacts=tuple(Contact(f, "point") for f in TIPS),
        constraint="rigid_grasp",
        object_frame="object",
        force_direction="centroid",
        motion="object",
        law="pd",
        kp=(100.0,),
        kd=(20.0,),
        nullspace_bias=False,
    )
    base.update(kw)
    return PidcConfig(**base)


def _normal_row(plant, context):
    J = plant.CalcJacobianTranslationalVelocity(
        context,
        JacobianWrtVariable.kV,
        plant.GetFrameByName("ee"),
        np.zeros(3),
        plant.world_frame(),
        plant.world_frame(),
    )
    bias = plant.CalcBiasTranslationalAcceleration(
        context,
        JacobianWrtVariable.kV,
        plant.GetFrameByName("ee"),
        np.zeros(3),
        plant.world_frame(),
        plant.world_frame(),
    ).reshape(3)
    return J[2:3], bias[2:3]


def _kkt(M, h, J_c, Jdot_v, tau):
    """Rigid-contact forward dynamics: [M Jᵀ; J 0][q̈; λ] = [τ − h; −J̇q̇]."""
    m, D = J_c.shape
    K = np.block([[M, J_c.T], [J_c, np.zeros((m, m))]])
    sol = np.linalg.solve(K, np.r_[tau - h, -Jdot_v])
    return sol[:D], sol[D:]


def _lwr_random_state(lwr, rng):
    """A random LWR state with q̇ on the constraint (ee normal velocity zero)."""
    plant = lwr.plant
    context = plant.CreateDefaultContext()
    q = lwr.default_q + 0.3 * rng.normal(size=7)
    plant.SetPositions(context, q)
    J, _ = _normal_row(plant, context)
    v = rng.normal(size=7)
    v -= np.linalg.pinv(J) @ (J @ v)
    plant.SetPositionsAndVelocities(context, np.r_[q, v])
    return context, q, v


def test_fully_actuated_pidc_is_eq_2_49(lwr):
    """With S = I, the controller's τ equals N_cτ_u + (I−N_c)τ_c of eq. 2.49 (independent numpy)."""
    rng = np.random.default_rng(1)
    plant = lwr.plant
    controller = ProjectedInverseDynamicsController(lwr, _lwr_config())
    cc = controller.CreateDefaultContext()
    for _ in range(3):
        context, q, v = _lwr_random_state(lwr, rng)
        refs = dict(
            position_desired=q + 0.1 * rng.normal(size=7),
            velocity_desired=rng.normal(size=7),
            acceleration_desired=rng.normal(size=7),
            contact_force_desired=[5.0],
        )
        _fix(controller, cc, dict(state=np.r_[q, v], **refs))
        tau = controller.get_torque_output_port().Eval(cc)
        M = plant.CalcMassMatrix(context)
        h = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
        J, Jdot_v = _normal_row(plant, context)
        N = np.eye(7) - np.linalg.pinv(J) @ J

        def N_at(x):
            c = plant.CreateDefaultContext()
            plant.SetPositions(c, x)
            Jx, _ = _normal_row(plant, c)
            return np.eye(7) - np.linalg.pinv(Jx) @ Jx

        step = 1e-6
        Ndot_v = (N_at(q + step * v) - N_at(q - step * v)) / (2 * step) @ v  # Ṅ_c q̇ by FD
        a = (
            refs["acceleration_desired"]
            + 100 * (refs["position_desired"] - q)
            + 20 * (refs["velocity_desired"] - v)
        )
        tau_u = M @ a + h
        M_c = N @ M + np.eye(7) - N
        epsilon = M @ np.linalg.solve(M_c, N @ (tau_u - h) + Ndot_v)  # eq. 2.48
        tau_c = J.T @ [-5.0] + h + epsilon
        expected = N @ tau_u + (np.eye(7) - N) @ tau_c  # eq. 2.49
        np.testing.assert_allclose(tau, expected, rtol=1e-6, atol=1e-6)
        # The constraint force is the desired one (robot pushes down with 5 N).
        qdd, lam = _kkt(M, h, J, Jdot_v, tau)
        np.testing.assert_allclose(lam, [-5.0], atol=1e-6)
        np.testing.assert_allclose(
            N @ qdd, N @ np.linalg.solve(M_c, N @ (tau_u - h) + Ndot_v), atol=1e-5
        )


def _hand_state(hand, rng, scale=0.05):
    """A perturbed grasp state with velocities on the rigid-grasp constraint.

    Default grasp, perturbed arms (the object then inconsistent is fine for the model terms).
    """
    plant = hand.plant
    terms = ModelTerms(plant, plant.CreateDefaultContext())
    q = hand.default_q.copy()
    q[:28] += scale * rng.normal(size=28)
    terms.set_state(np.r_[q, np.zeros(34)])
    contacts = ContactSet(
        hand,
        [ContactPoint(f) for f in TIPS],
        mode="relative",
        object_frame="object",
        virtual_object=True,
    )
    k = contacts.evaluate(terms)
    v = rng.normal(size=34) * 0.3
    v -= np.linalg.pinv(k.J_c_rows) @ (k.J_c_rows @ v)
    terms.set_state(np.r_[q, v])
    return terms, contacts, q, v


def _hand_refs(rng, **kw):
    refs = dict(
        position_desired=np.array([0.0, 0.0, 0.3]) + 0.02 * rng.normal(size=3),
        velocity_desired=0.1 * rng.normal(size=3),
        acceleration_desired=0.2 * rng.normal(size=3),
        orientation_desired=[1.0, 0.0, 0.0, 0.0],
        contact_force_desired=[60.0] * 4,
    )
    refs.update(kw)
    return refs


def test_hand_decoupling_and_underactuation(hand):
    """Hand (eq. 5.7): decoupled motion and squeeze, resolved underactuation.

    Passive torques vanish, the desired squeeze does not change q̈, and the object follows
    ẍ_cmd of the PD law exactly (rigid-grasp KKT dynamics).
    """
    rng = np.random.default_rng(2)
    controller = ProjectedInverseDynamicsController(hand, _hand_config())
    cc = controller.CreateDefaultContext()
    for _ in range(2):
        terms, contacts, q, v = _hand_state(hand, rng)
        refs = _hand_refs(rng)
        _fix(controller, cc, dict(state=np.r_[q, v], **refs))
        tau = controller.get_torque_output_port().Eval(cc)
        full = controller.Evaluate(cc).tau
        np.testing.assert_allclose(full[28:], 0.0, atol=1e-8)  # (I − S)τ = 0 (eq. 5.1)
        k = contacts.evaluate(terms)
        M, h = terms.mass_matrix(), terms.h()
        qdd, lam = _kkt(M, h, k.J_c_rows, k.Jdot_c_rows_v, full)
        _fix(controller, cc, {"contact_force_desired": [20.0, 35.0, 80.0, 50.0]})
        qdd2, lam2 = _kkt(M, h, k.J_c_rows, k.Jdot_c_rows_v, controller.Evaluate(cc).tau)
        np.testing.assert_allclose(qdd2, qdd, atol=1e-7)  # wrench control does not move
        assert np.abs(lam2 - lam).max() > 1.0
        # Object acceleration (Drake's Jacobian of the object frame) = ẍ_cmd.
        frame = hand.frame("object")
        J_O = drake_to_thesis_rows(terms.jacobian_spatial(frame))
        a_O = J_O @ qdd + drake_to_thesis_rows(terms.jdot_v_spatial(frame))
        error = controller.GetOutputPort("task_error").Eval(cc)
        error_dot = np.r_[refs["velocity_desired"], np.zeros(3)] - J_O @ v
        a_cmd = np.r_[refs["acceleration_desired"], np.zeros(3)] + 100 * error + 20 * error_dot
        np.testing.assert_allclose(a_O, a_cmd, atol=1e-6)
        assert tau.shape == (28,)


def test_hand_torque_equals_thesis_object_jacobian_kernels(hand):
    """The J_O-based PIDC torque equals the thesis's J_o = (G⁺)ᵀJ_ee construction.

    Built from object_jacobian and the object_impedance kernel (eqs. 5.16–5.17) on the rigid-
    grasp constraint.
    """
    rng = np.random.default_rng(3)
    delta = 2.0
    controller = ProjectedInverseDynamicsController(hand, _hand_config(delta=delta))
    cc = controller.CreateDefaultContext()
    terms, contacts, q, v = _hand_state(hand, rng)
    refs = _hand_refs(rng, position_desired=[0.0, 0.0, 0.3], velocity_desired=np.zeros(3))
    # Zero pose error: put the reference at the current object pose.
    X = terms.pose(hand.frame("object"))
    refs["position_desired"] = X.translation()
    refs["orientation_desired"] = X.rotation().ToQuaternion().wxyz()
    refs["velocity_desired"] = v[31:34]
    _fix(controller, cc, dict(state=np.r_[q, v], **refs))
    tau = controller.Evaluate(cc).tau
    k = contacts.evaluate(terms)
    M, h = terms.mass_matrix(), terms.h()
    ns = ContactNullspace(k.J_c_rows)
    J_o = object_jacobian(k.G, k.J_ee)
    Jdot_o_v = object_jacobian_bias(k.G, k.G_dot, k.J_ee, k.Jdot_ee_v, v)
    Ndot_v = ns.derivative_times_velocity(k.Jdot_c_rows_v)
    zero = np.zeros((6, 6))
    w_err = np.r_[np.zeros(3), -J_o[3:] @ v]  # ω_ref = 0
    a_cmd = np.r_[refs["acceleration_desired"], np.zeros(3)] + 20 * w_err
    imp = object_impedance(
        ns,
        M,
        h,
        J_o,
        Jdot_o_v,
        Ndot_v,
        v,
        a_ref=a_cmd,
        x_err=np.zeros(6),
        v_err=np.zeros(6),
        K=zero,
        D=zero,
        delta=delta,
    )
    F = centroid_contact_forces(k.p_WC, 60.0).reshape(-1)
    qdd = ns.solve_constrained_inertia(M, ns.apply(imp.tau_u - h) + Ndot_v)
    tau_c = k.J_c_rows.T @ F + h + M @ qdd
    actuated = np.r_[np.ones(28, bool), np.zeros(6, bool)]
    expected = PidcProjection(ns, actuated).torque(imp.tau_u, tau_c)
    np.testing.assert_allclose(tau, expected, rtol=1e-6, atol=1e-6)


def test_constraint_rows_and_free_body_jacobian_match_kernels(hand):
    """The controller's J_c rows and free-body Jacobian equal the kernels' and Drake's.

    Rigid-grasp J_c rows = ContactSet.J_c_rows; the constant free-body Jacobian equals Drake's
    object-frame Jacobian.
    """
    rng = np.random.default_rng(4)
    controller = ProjectedInverseDynamicsController(hand, _hand_config())
    terms, contacts, q, v = _hand_state(hand, rng)
    k = contacts.evaluate(terms)
    J_c, Jdot_v, *_ = controller._constraint(terms, np.ones(4, bool))
    np.testing.assert_allclose(J_c, k.J_c_rows, atol=1e-12)
    np.testing.assert_allclose(Jdot_v, k.Jdot_c_rows_v, atol=1e-9)
    J, Jdot = controller._free_body_jacobian(terms, controller._object_frame)
    frame = hand.frame("object")
    np.testing.assert_allclose(J, drake_to_thesis_rows(terms.jacobian_spatial(frame)), atol=1e-12)
    np.testing.assert_allclose(Jdot, drake_to_thesis_rows(terms.jdot_v_spatial(frame)), atol=1e-9)


def test_object_model_input_sets_the_supported_weight(hand):
    """The object_model input sets the weight the predicted contact forces carry.

    At rest on target they sum to m_model·g (eqs. 5.8–5.9); m_o = 0 carries nothing.
    """
    controller = ProjectedInverseDynamicsController(hand, _hand_config(nullspace_bias=True))
    cc = controller.CreateDefaultContext()
    q = hand.default_q
    refs = _hand_refs(
        np.random.default_rng(0),
        position_desired=[0, 0, 0.3],
        velocity_desired=np.zeros(3),
        acceleration_desired=np.zeros(3),
    )
    _fix(controller, cc, dict(state=np.r_[q, np.zeros(34)], **refs))
    for mass in (9.2, 12.2, 0.0):
        inertia = np.diag([0.1, 0.1, 0.15]) * mass / 9.2
        from primo.systems.controllers.pidc.object_dynamics import ObjectModel

        _fix(controller, cc, {"object_model": object_model_vector(ObjectModel(mass, inertia))})
        forces = controller.GetOutputPort("contact_force").Eval(cc).reshape(4, 3)
        np.testing.assert_allclose(forces.sum(axis=0), [0, 0, mass * 9.81], atol=1e-6)


def test_bad_inputs_raise_or_flag(hand, lwr, caplog):
    """Bad inputs raise clear errors or are flagged, never NaN torques.

    Empty set, unknown names, negative mass, invalid inertia, negative force, NaN state →
    clear errors; a force outside the friction cone is flagged and logged (finite τ).
    """
    with pytest.raises(UnknownNameError):
        ProjectedInverseDynamicsController(hand, _hand_config(contacts=(Contact("arm9.tip"),)))
    with pytest.raises(UnknownNameError):
        ProjectedInverseDynamicsController(hand, _hand_config(motion="magic"))
    with pytest.raises(ContactError):
        ProjectedInverseDynamicsController(lwr, _lwr_config(contacts=()))
    controller = ProjectedInverseDynamicsController(hand, _hand_config(mu=0.05))
    cc = controller.CreateDefaultContext()
    refs = _hand_refs(np.random.default_rng(0))
    _fix(controller, cc, dict(state=np.r_[hand.default_q, np.zeros(34)], **refs))
    with caplog.at_level(logging.WARNING, logger="primo.pidc"):
        tau = controller.get_torque_output_port().Eval(cc)
    assert np.all(np.isfinite(tau))
    assert controller.GetOutputPort("friction_violation").Eval(cc)[0] == 1.0
    assert np.all(controller.GetOutputPort("friction_margin").Eval(cc) < 0)
    assert "friction cone" in caplog.text
    bad = {
        "object_model": [[-1.0, 0.1, 0.1, 0.1, 0, 0, 0], ObjectModelError],
        "contact_active": [[0.0, 0.0, 0.0, 0.0], ContactError],
        "contact_force_desired": [[-1.0, 10.0, 10.0, 10.0], ContactError],
    }
    for port, (value, error) in bad.items():
        context = controller.CreateDefaultContext()
        _fix(controller, context, dict(state=np.r_[hand.default_q, np.zeros(34)], **refs))
        _fix(controller, context, {port: value})
        with pytest.raises(error):
            controller.get_torque_output_port().Eval(context)
    context = controller.CreateDefaultContext()
    _fix(controller, context, dict(state=np.r_[hand.default_q, np.zeros(34)], **refs))
    _fix(controller, context, {"object_model": [1.0, 0.1, 0.1, 0.5, 0, 0, 0]})  # I₁+I₂ < I₃
    with pytest.raises(ObjectModelError):
        controller.get_torque_output_port().Eval(context)
    state = np.r_[hand.default_q, np.zeros(34)]
    state[3] = np.nan
    controller.get_state_input_port().FixValue(context, state)
    with pytest.raises(NonFiniteInputError):
        controller.get_torque_output_port().Eval(context)


def test_contact_switching_drops_rows(hand):
    """Switching one finger off removes its rows: its predicted force is zero, the rest hold."""
    controller = ProjectedInverseDynamicsController(hand, _hand_config(nullspace_bias=True))
    cc = controller.CreateDefaultContext()
    refs = _hand_refs(np.random.default_rng(0))
    _fix(controller, cc, dict(state=np.r_[hand.default_q, np.zeros(34)], **refs))
    _fix(controller, cc, {"contact_active": [1.0, 1.0, 1.0, 0.0]})
    forces = controller.GetOutputPort("contact_force").Eval(cc).reshape(4, 3)
    np.testing.assert_allclose(forces[3], 0.0)
    tick = controller._result.Eval(cc)
    assert [bool(a) for a in tick.active] == [True, True, True, False]
    assert tick.J_c.shape[0] == 9  # three point contacts × 3 rows: finger 4's rows are gone
    assert np.all(np.linalg.norm(forces[:3], axis=1) > 1.0)  # [N] the other three still push
    assert np.all(np.isfinite(controller.get_torque_output_port().Eval(cc)))


def test_autodiff_matches_float(hand):
    """ToAutoDiffXd gives the float torque (scalar-generic path vs LAPACK fast path)."""
    from pydrake.autodiffutils import AutoDiffXd, InitializeAutoDiff

    rng = np.random.default_rng(5)
    controller = ProjectedInverseDynamicsController(
        hand, _hand_config(nullspace_bias=True, posture_kp=10.0)
    )
    terms, _, q, v = _hand_state(hand, rng)
    refs = _hand_refs(rng)
    cc = controller.CreateDefaultContext()
    _fix(controller, cc, dict(state=np.r_[q, v], **refs))
    tau = controller.get_torque_output_port().Eval(cc)
    ad = controller.ToAutoDiffXd()
    ac = ad.CreateDefaultContext()
    for name, value in dict(state=np.r_[q, v], **refs).items():
        ad.GetInputPort(name).FixValue(ac, np.array([AutoDiffXd(x) for x in np.ravel(value)]))
    x = InitializeAutoDiff(np.r_[q, v]).reshape(-1)
    ad.get_state_input_port().FixValue(ac, x)
    tau_ad = ad.get_torque_output_port().Eval(ac)
    np.testing.assert_allclose([t.value() for t in tau_ad], tau, rtol=1e-8, atol=1e-8)
    assert tau_ad[0].derivatives().size == 69
    # The diagnostics: the AutoDiffXd controller takes the generic loops, the float one the
    # compiled kernel; both report the same forces, margins, speeds and verdict.
    for name in ("contact_force", "friction_margin", "constraint_velocity", "friction_violation"):
        expected = controller.GetOutputPort(name).Eval(cc)
        got = [getattr(x, "value", lambda x=x: x)() for x in ad.GetOutputPort(name).Eval(ac)]
        np.testing.assert_allclose(got, expected, rtol=1e-8, atol=1e-8, err_msg=name)
    # This perturbed state predicts forces outside the cones (violation 1 on both paths); the
    # grasp at rest is inside them: 0 on both.
    assert controller.GetOutputPort("friction_violation").Eval(cc)[0] == 1.0
    rest = hand_pidc_inputs(hand)
    rest.pop("object_model")
    _fix(controller, cc, rest)
    for name, value in rest.items():
        ad.GetInputPort(name).FixValue(ac, np.array([AutoDiffXd(x) for x in np.ravel(value)]))
    assert controller.GetOutputPort("friction_violation").Eval(cc)[0] == 0.0
    assert ad.GetOutputPort("friction_violation").Eval(ac)[0].value() == 0.0


def test_sot_baseline_realizes_force_and_task(lwr):
    """SoT (eq. 2.41): constraint force = F_des and the task acceleration = ẍ_cmd (KKT)."""
    rng = np.random.default_rng(6)
    plant = lwr.plant
    config = _lwr_config(motion="task", task_frame="ee", task_axes="xy", kp=(50.0,), kd=(10.0,))
    controller = StackOfTasksContactController(lwr, config)
    cc = controller.CreateDefaultContext()
    context, q, v = _lwr_random_state(lwr, rng)
    refs = dict(
        position_desired=[0.5, 0.1],
        velocity_desired=[0.1, 0.0],
        acceleration_desired=[0.3, -0.2],
        contact_force_desired=[5.0],
    )
    _fix(controller, cc, dict(state=np.r_[q, v], **refs))
    tau = controller.get_torque_output_port().Eval(cc)
    M = plant.CalcMassMatrix(context)
    h = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    J, Jdot_v = _normal_row(plant, context)
    qdd, lam = _kkt(M, h, J, Jdot_v, tau)
    np.testing.assert_allclose(lam, [-5.0], atol=1e-6)
    frame = plant.GetFrameByName("ee")
    W = plant.world_frame()
    Jt = plant.CalcJacobianTranslationalVelocity(
        context, JacobianWrtVariable.kV, frame, np.zeros(3), W, W
    )[:2]
    bias = plant.CalcBiasTranslationalAcceleration(
        context, JacobianWrtVariable.kV, frame, np.zeros(3), W, W
    ).reshape(3)[:2]
    error = controller.GetOutputPort("task_error").Eval(cc)
    a_cmd = (
        np.array(refs["acceleration_desired"])
        + 50 * error
        + 10 * (np.array(refs["velocity_desired"]) - Jt @ v)
    )
    np.testing.assert_allclose(Jt @ qdd + bias, a_cmd, atol=1e-6)
    # Same property for PIDC's eq. 2.51.
    pidc = ProjectedInverseDynamicsController(lwr, config)
    pc = pidc.CreateDefaultContext()
    _fix(pidc, pc, dict(state=np.r_[q, v], **refs))
    qdd_p, lam_p = _kkt(M, h, J, Jdot_v, pidc.get_torque_output_port().Eval(pc))
    np.testing.assert_allclose(Jt @ qdd_p + bias, a_cmd, atol=1e-6)
    np.testing.assert_allclose(lam_p, [-5.0], atol=1e-6)


def test_sot_rejects_underactuated(hand):
    """The SoT baseline is for fully actuated robots only."""
    from primo.systems.core.errors import ModelError

    with pytest.raises(ModelError):
        StackOfTasksContactController(hand, _hand_config())


def test_fit_rigid_transform_recovers_pose():
    """A random rigid transform of random points is recovered to 1e-12; collinear → error."""
    from pydrake.math import RollPitchYaw, RotationMatrix

    rng = np.random.default_rng(7)
    p_A = rng.normal(size=(5, 3))
    R = RotationMatrix(RollPitchYaw(rng.normal(size=3))).matrix()
    p = rng.normal(size=3)
    R_fit, p_fit = fit_rigid_transform(p_A, p_A @ R.T + p)
    np.testing.assert_allclose(R_fit, R, atol=1e-12)
    np.testing.assert_allclose(p_fit, p, atol=1e-12)
    with pytest.raises(ContactError):
        fit_rigid_transform(np.outer(np.arange(3.0), [1, 0, 0]), np.zeros((3, 3)))


def _kabsch_svd_reference(p_A, p_W):
    """Kabsch by numpy's SVD with the det-correction (the reference for Horn's method)."""
    c_A, c_W = p_A.mean(axis=0), p_W.mean(axis=0)
    U, _, Vt = np.linalg.svd((p_A - c_A).T @ (p_W - c_W))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, c_W - R @ c_A


@pytest.mark.parametrize("case", ["general", "coplanar", "noisy", "reflection"])
def test_rigid_grasp_kernel_equals_svd_kabsch_and_least_squares(case):
    """Horn's quaternion pose = SVD Kabsch (1e-10; its quaternion = Drake's of R), twist = lstsq.

    "coplanar": four points in a plane (the hand's fingertips); "noisy": the points do not fit
    exactly; "reflection": a mirrored point set (the det-correction's case).
    """
    from pydrake.math import RollPitchYaw, RotationMatrix

    from primo.systems.controllers.pidc.contact import grasp_matrix, partial_grasp_matrix
    from primo.systems.controllers.pidc.object_dynamics import estimate_object_twist
    from primo.systems.monitors.estimators import rigid_grasp_estimate_kernel

    rng = np.random.default_rng(21)
    for _ in range(10):
        p_A = rng.normal(size=(4, 3))
        if case == "coplanar":
            p_A[:, 2] = 0.1
        R = RotationMatrix(RollPitchYaw(rng.normal(size=3))).matrix()
        p_W = p_A @ R.T + rng.normal(size=3)
        if case == "noisy":
            p_W += 0.05 * rng.normal(size=p_W.shape)
        if case == "reflection":
            p_W = p_W * [1.0, 1.0, -1.0]
        v_W = rng.normal(size=(4, 3))
        c_A = p_A.mean(axis=0)
        R_k, p_k, twist, quat = np.zeros((3, 3)), np.zeros(3), np.zeros(6), np.zeros(4)
        assert rigid_grasp_estimate_kernel(p_A - c_A, c_A, p_W, v_W, R_k, p_k, twist, quat) == 0
        R_ref, p_ref = _kabsch_svd_reference(p_A, p_W)
        np.testing.assert_allclose(R_k, R_ref, atol=1e-10)
        np.testing.assert_allclose(quat, RotationMatrix(R_ref).ToQuaternion().wxyz(), atol=1e-10)
        np.testing.assert_allclose(p_k, p_ref, atol=1e-10)
        G_a = grasp_matrix([partial_grasp_matrix(p - p_k, point=True) for p in p_W])
        np.testing.assert_allclose(twist, estimate_object_twist(G_a, v_W.reshape(-1)), atol=1e-10)


def test_estimator_exact_on_rigid_grasp(hand):
    """The rigid-grasp estimator is exact when the grasp moves rigidly.

    With the object and fingertips moving consistently the estimate equals the true object pose
    and twist; the closed-form twist equals the kernel's.
    """
    rng = np.random.default_rng(8)
    estimator = ObjectStateEstimator(hand, TIPS, "object")
    terms, contacts, q, v = _hand_state(hand, rng, scale=0.0)  # default grasp, v on J_c
    x = np.r_[q, v]
    p_WO, R_WO, twist = estimator.estimate(x)
    X = terms.pose(hand.frame("object"))
    np.testing.assert_allclose(p_WO, X.translation(), atol=1e-12)
    np.testing.assert_allclose(R_WO, X.rotation().matrix(), atol=1e-12)
    np.testing.assert_allclose(twist, np.r_[v[31:34], v[28:31]], atol=1e-9)
    np.testing.assert_allclose(estimator.estimate_with_kernels(x), twist, atol=1e-9)
    context = estimator.CreateDefaultContext()
    estimator.get_plant_state_input_port().FixValue(context, x)
    np.testing.assert_allclose(estimator.get_state_output_port().Eval(context), x, atol=1e-9)


def _compare_fast_and_generic(controller, context):
    assert controller._provider.compiled, controller.model_terms_reason()
    fast = controller._run_tick(context, controller._provider)
    assert fast.projection == "rotated_kernel"  # the compiled float projection applies
    generic = controller._run_tick(context, controller._generic_provider())
    assert generic.projection == "nullspace"
    scale = max(1.0, np.abs(generic.tau).max())
    np.testing.assert_allclose(fast.tau, generic.tau, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(fast.u, generic.u, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(fast.lam, generic.lam, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(fast.task_error, generic.task_error, atol=1e-12)
    np.testing.assert_allclose(fast.J_c, generic.J_c, atol=1e-12)
    np.testing.assert_array_equal(fast.active, generic.active)


@pytest.mark.parametrize(
    "options",
    [
        dict(law="pd", nullspace_bias=True, posture_kp=25.0, posture_kd=10.0),
        dict(law="impedance", kp=(400.0, 500.0, 600.0, 50.0, 60.0, 70.0), kd=(40.0,), delta=2.0),
    ],
)
def test_fast_tick_equals_generic_tick_hand(hand, options):
    """The float fast tick (rotated coordinates) gives the generic tick's τ, λ and x̃.

    Hand (rigid grasp, object pose task, eq. 5.7 with S of eq. 5.15), with an object model
    input, offsets at the fingertip surface, all contacts and one switched off.
    """
    rng = np.random.default_rng(11)
    config = _hand_config(
        contacts=tuple(Contact(f, "point", offset=(0.0, 0.0, 0.025)) for f in TIPS), **options
    )
    controller = ProjectedInverseDynamicsController(hand, config)
    context = controller.CreateDefaultContext()
    terms, _, q, v = _hand_state(hand, rng)
    _fix(controller, context, dict(state=np.r_[q, v], **_hand_refs(rng)))
    _fix(controller, context, {"object_model": [8.0, 0.2, 0.25, 0.3, 0.01, 0.0, 0.02]})
    _compare_fast_and_generic(controller, context)
    _fix(controller, context, {"contact_active": [1.0, 1.0, 0.0, 1.0]})
    _compare_fast_and_generic(controller, context)


def test_fast_tick_equals_generic_tick_floating_base():
    """ANYmal (absolute point feet with normals, floating-base pose task): fast = generic tick."""
    anymal = models.load("anymal")
    rng = np.random.default_rng(12)
    config = anymal_feet_pidc_config(
        constraint="absolute",
        force_direction="normal",
        law="impedance",
        posture_kp=0.0,
        posture_kd=0.0,
    )
    controller = ProjectedInverseDynamicsController(anymal, config)
    context = controller.CreateDefaultContext()
    q = anymal.default_q.copy()
    q[7:] += 0.05 * rng.normal(size=q.size - 7)
    v = 0.2 * rng.normal(size=anymal.plant.num_velocities())
    _fix(
        controller,
        context,
        dict(
            state=np.r_[q, v],
            position_desired=q[4:7] + 0.01 * rng.normal(size=3),
            velocity_desired=0.1 * rng.normal(size=3),
            acceleration_desired=0.1 * rng.normal(size=3),
            orientation_desired=[1.0, 0.0, 0.0, 0.0],
            contact_force_desired=[50.0, 60.0, 70.0, 80.0],
        ),
    )
    _compare_fast_and_generic(controller, context)
    tau = controller.Evaluate(context).tau
    np.testing.assert_allclose(tau[:6], 0.0, atol=1e-8)  # passive base: (I − S)τ = 0


def test_diagnostics_are_computed_only_when_evaluated(hand, monkeypatch):
    """The torque output does not compute the diagnostics; a diagnostic output does, once."""
    probe = ProjectedInverseDynamicsController(hand, _hand_config())
    Impl = type(probe)
    calls = []
    original = Impl._calc_diagnostics

    def counting(self, context, value):
        calls.append(1)
        return original(self, context, value)

    monkeypatch.setattr(Impl, "_calc_diagnostics", counting)
    controller = ProjectedInverseDynamicsController(hand, _hand_config())
    context = controller.CreateDefaultContext()
    _fix(
        controller,
        context,
        dict(state=np.r_[hand.default_q, np.zeros(34)], **_hand_refs(np.random.default_rng(0))),
    )
    controller.get_torque_output_port().Eval(context)
    assert not calls
    controller.GetOutputPort("friction_margin").Eval(context)
    controller.GetOutputPort("slip").Eval(context)
    assert len(calls) == 1


@pytest.mark.parametrize("solver", ["osqp", "clarabel"])
def test_qp_force_distribution_keeps_predicted_forces_in_the_cones(hand, solver):
    """force_distribution="qp": the hand holding the 9.2 kg box with a 5 N squeeze (μ = 0.5).

    The heuristic's predicted contact forces leave the friction cones (flagged); with the QP
    every predicted force is inside with the requested 2 N margin (pyramid, 1e-6), no
    violation is flagged, and the motion part is unchanged: N_c τ equals the heuristic's
    (1e-9 relative; the QP only changes the internal forces). Float only: the AutoDiffXd tick
    raises ConfigError; SoT with the QP is a ConfigError.
    """
    from primo.systems.controllers.pidc.contact_nullspace import ContactNullspace

    base = dict(mu=0.5, posture_kp=5.0, posture_kd=10.0)
    heuristic = ProjectedInverseDynamicsController(hand, _hand_config(**base))
    qp = ProjectedInverseDynamicsController(
        hand,
        _hand_config(
            **base, force_distribution="qp", qp_solver=solver, qp_margin=2.0, qp_force_min=1.0
        ),
    )
    results = []
    for controller in (heuristic, qp):
        context = controller.CreateDefaultContext()
        _fix(controller, context, hand_pidc_inputs(hand, 5.0))
        margin = controller.GetOutputPort("friction_margin").Eval(context).copy()
        violation = controller.GetOutputPort("friction_violation").Eval(context)[0]
        tick = controller._result.Eval(context)
        results.append((margin, violation, tick))
    (m_h, v_h, t_h), (m_q, v_q, t_q) = results
    assert v_h == 1.0 and m_h.min() < 0
    assert v_q == 0.0 and m_q.min() >= 2.0 - 1e-6
    N_c = ContactNullspace(t_h.J_c).matrix()
    scale = np.abs(N_c @ t_h.tau).max()
    np.testing.assert_allclose(N_c @ t_q.tau, N_c @ t_h.tau, atol=1e-9 * scale)
    differentiable = qp.ToAutoDiffXd()
    context = differentiable.CreateDefaultContext()
    _fix(differentiable, context, hand_pidc_inputs(hand, 5.0))
    with pytest.raises(ConfigError, match="float-only"):
        differentiable.get_torque_output_port().Eval(context)
    with pytest.raises(ConfigError):
        StackOfTasksContactController(hand, _hand_config(force_distribution="qp"))
    with pytest.raises(ConfigError):
        ProjectedInverseDynamicsController(hand, _hand_config(force_distribution="qp", qp_facets=2))


@pytest.mark.parametrize("normal", [(0.0, 1.0), (0.0, 0.0, 0.0)])
def test_contact_normal_must_be_a_nonzero_3_vector(lwr, normal):
    """A normal of 2 entries, or the zero 3-vector, is refused at construction by name."""
    config = _lwr_config(contacts=(Contact("ee", "normal", normal),))
    with pytest.raises(ConfigError, match="'ee': normal must be a nonzero 3-vector"):
        ProjectedInverseDynamicsController(lwr, config)


def test_reference_ports_by_name(lwr):
    """get_reference_input_port returns the named motion input; an unknown name is refused."""
    controller = ProjectedInverseDynamicsController(lwr, _lwr_config())
    port = controller.get_reference_input_port("position_desired")
    assert port.get_name() == "position_desired" and port.size() == 7
    assert set(controller.reference_port_names()) >= {"position_desired", "velocity_desired"}
    with pytest.raises(UnknownNameError, match="orientation_desired"):
        controller.get_reference_input_port("orientation_desired")


def test_task_motion_with_orientation_reports_both_errors(lwr):
    """motion="task" with task_orientation: x̃ = [(p_des − p_WE)_xy; rot. vector of R_des R_WEᵀ].

    Computed here from Drake's ee pose and scipy's rotation vector (1e-12); the torque is
    finite and moderate. The reference orientation is the identity quaternion. The task has
    the x-y position only: the table contact fixes z (an xyz task there is singular: a
    ContactError, see below).
    """
    from scipy.spatial.transform import Rotation

    config = _lwr_config(
        motion="task",
        task_frame="ee",
        task_axes="xy",
        kp=(100.0,),
        kd=(20.0,),
        task_orientation=True,
        posture_kp=10.0,
        posture_kd=2.0,
    )
    controller = ProjectedInverseDynamicsController(lwr, config)
    assert controller.GetInputPort("orientation_desired").size() == 4
    rng = np.random.default_rng(2)
    context, q, v = _lwr_random_state(lwr, rng)
    cc = controller.CreateDefaultContext()
    p_des = np.array([0.1, -0.2])
    _fix(
        controller,
        cc,
        dict(
            state=np.r_[q, v],
            position_desired=p_des,
            velocity_desired=np.zeros(2),
            acceleration_desired=np.zeros(2),
            orientation_desired=[1.0, 0.0, 0.0, 0.0],
            contact_force_desired=[5.0],
        ),
    )
    X_WE = lwr.plant.CalcRelativeTransform(context, lwr.plant.world_frame(), lwr.frame("ee"))
    expected = np.r_[
        p_des - X_WE.translation()[:2], Rotation.from_matrix(X_WE.rotation().matrix().T).as_rotvec()
    ]
    error = controller.GetOutputPort("task_error").Eval(cc)
    np.testing.assert_allclose(error, expected, atol=1e-12)
    assert np.abs(controller.get_torque_output_port().Eval(cc)).max() < 1e4  # [N·m]


def test_task_motion_without_active_contacts_realizes_the_task_acceleration(lwr):
    """No active contact (N_c = I, S = I): the torque realizes ẍ_cmd of eq. 2.13 exactly.

    Drake's forward dynamics under the torque give J q̈ + J̇ q̇ = a_des + K x̃ + D x̃̇ (1e-8).

    Independent of the controller's algebra: q̈ = M⁻¹(τ − C q̇ + τ_g) from Drake's terms.
    """
    plant = lwr.plant
    config = _lwr_config(
        motion="task", task_frame="ee", allow_empty=True, posture_kp=10.0, posture_kd=2.0
    )
    controller = ProjectedInverseDynamicsController(lwr, config)
    rng = np.random.default_rng(4)
    context, q, v = _lwr_random_state(lwr, rng)
    refs = dict(
        position_desired=[0.1, -0.2, 0.6],
        velocity_desired=[0.05, 0.0, -0.1],
        acceleration_desired=[0.3, 0.2, -0.1],
        contact_force_desired=[5.0],
        contact_active=[0.0],
    )
    cc = controller.CreateDefaultContext()
    _fix(controller, cc, dict(state=np.r_[q, v], **refs))
    tau = controller.get_torque_output_port().Eval(cc)
    M = plant.CalcMassMatrix(context)
    h = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    qdd = np.linalg.solve(M, tau - h)
    W, ee = plant.world_frame(), lwr.frame("ee")
    J = plant.CalcJacobianTranslationalVelocity(
        context, JacobianWrtVariable.kV, ee, np.zeros(3), W, W
    )
    Jdot_v = plant.CalcBiasTranslationalAcceleration(
        context, JacobianWrtVariable.kV, ee, np.zeros(3), W, W
    ).reshape(-1)
    p = plant.CalcPointsPositions(context, ee, np.zeros(3), W).reshape(-1)
    x_cmd = (
        np.asarray(refs["acceleration_desired"])
        + 100.0 * (np.asarray(refs["position_desired"]) - p)
        + 20.0 * (np.asarray(refs["velocity_desired"]) - J @ v)
    )
    np.testing.assert_allclose(J @ qdd + Jdot_v, x_cmd, rtol=1e-8, atol=1e-8)
    # No active contact: no predicted force, so no friction-cone violation is reported.
    assert controller.GetOutputPort("friction_violation").Eval(cc)[0] == 0.0


def test_full_contacts_are_allowed_with_the_rigid_grasp(hand):
    """'full' (6-row) fingertip contacts build with the rigid grasp.

    Only 'normal' rows need the absolute constraint.
    """
    full = tuple(Contact(f, "full") for f in TIPS)
    controller = ProjectedInverseDynamicsController(hand, _hand_config(contacts=full))
    assert controller.num_contacts == 4
    with pytest.raises(ConfigError, match="'normal' contacts need the absolute constraint"):
        ProjectedInverseDynamicsController(
            hand, _hand_config(contacts=(Contact(TIPS[0], "normal", (1.0, 0.0, 0.0)),))
        )


def test_given_and_radial_normals_mix_per_contact(hand):
    """One fingertip with a given normal, three radial: each margin uses its own normal.

    The squeeze points to the centroid whatever the normals, so the predicted forces equal
    the all-radial controller's; the margins of the radial three are equal too, and the given
    one's is friction_cone_margins of that force with the given normal (1e-9).
    """
    inputs = hand_pidc_inputs(hand)
    given = (0.0, 0.0, 1.0)
    mixed_contacts = (Contact(TIPS[0], "point", given),) + tuple(Contact(f) for f in TIPS[1:])
    outputs = []
    for contacts in (tuple(Contact(f) for f in TIPS), mixed_contacts):
        controller = ProjectedInverseDynamicsController(hand, _hand_config(contacts=contacts))
        cc = controller.CreateDefaultContext()
        _fix(controller, cc, inputs)
        outputs.append(
            {
                name: np.array(controller.GetOutputPort(name).Eval(cc))
                for name in ("contact_force", "friction_margin")
            }
        )
    radial, mixed = outputs
    np.testing.assert_allclose(mixed["contact_force"], radial["contact_force"], atol=1e-9)
    np.testing.assert_allclose(
        mixed["friction_margin"][1:], radial["friction_margin"][1:], atol=1e-9
    )
    F0 = mixed["contact_force"][:3]
    expected = friction_cone_margins(F0[None, :], np.array([given]), 1.0).margin[0]
    assert mixed["friction_margin"][0] == pytest.approx(expected, abs=1e-9)
    assert abs(mixed["friction_margin"][0] - radial["friction_margin"][0]) > 1e-3


def test_a_task_direction_the_contacts_fix_is_an_error_not_a_1e16_torque():
    """A task direction the contacts fix: ContactError, not a 1.8e16 N·m torque.

    LWR with the tool on a table (normal row z) and an xyz end-effector task: Λ_c⁻¹'s z row is
    ~1e-32, a Cholesky pivot positive by roundoff alone; the tick used to return it.
    """
    from primo import models
    from primo.systems.controllers.pidc.config import Contact, PidcConfig
    from primo.systems.controllers.pidc.contact import ContactError
    from primo.systems.controllers.pidc.controller import ProjectedInverseDynamicsController

    model = models.load("lwr")
    config = PidcConfig(
        contacts=(Contact("ee", "normal", (0.0, 0.0, 1.0)),),
        motion="task",
        task_frame="ee",
        task_axes="xyz",
    )
    controller = ProjectedInverseDynamicsController(model, config)
    context = controller.CreateDefaultContext()
    inputs = dict(
        state=np.r_[model.default_q + 0.1, np.zeros(7)],
        position_desired=[0.1, -0.2, 0.3],
        velocity_desired=[0.0, 0.0, 0.0],
        acceleration_desired=[0.0, 0.0, 0.0],
        contact_force_desired=[5.0],
    )
    for name, value in inputs.items():
        controller.GetInputPort(name).FixValue(context, np.asarray(value, dtype=float))
    with pytest.raises(ContactError, match="'pidc'.*Λ_c is singular"):
        controller.get_torque_output_port().Eval(context)
    # The same task without the fixed direction is fine (finite, moderate torques).
    config_xy = PidcConfig(contacts=config.contacts, motion="task", task_frame="ee", task_axes="xy")
    controller = ProjectedInverseDynamicsController(model, config_xy)
    context = controller.CreateDefaultContext()
    inputs.update(position_desired=[0.1, -0.2], velocity_desired=[0.0, 0.0],
                  acceleration_desired=[0.0, 0.0])  # fmt: skip
    for name, value in inputs.items():
        controller.GetInputPort(name).FixValue(context, np.asarray(value, dtype=float))
    assert np.abs(controller.get_torque_output_port().Eval(context)).max() < 1e4
