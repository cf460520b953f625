"""Task terms (eqs. 2.1–2.3, 2.13, 2.16, 4.29) against independent computations."""

import numpy as np
import pytest
from pydrake.math import RollPitchYaw, RotationMatrix
from scipy.spatial.transform import Rotation

from primo import models
from primo.systems.controllers.tasks import (
    CartesianOrientationTask,
    CartesianPositionTask,
    PostureTask,
    impedance_force,
    induced_task_acceleration,
    operational_space_force,
    rotation_vector,
    task_inertia,
    task_torque,
)
from primo.systems.core.errors import ConfigError
from primo.systems.dynamics.model_terms import ModelTerms
from primo.systems.numerics import linalg


@pytest.fixture(scope="module")
def lwr():
    """The lwr model (controller plant, no geometry)."""
    return models.load("lwr")


def _terms(model, rng):
    plant = model.plant
    terms = ModelTerms(plant, plant.CreateDefaultContext())
    q = model.default_q + 0.3 * rng.standard_normal(plant.num_positions())
    terms.set_state(np.r_[q, rng.standard_normal(plant.num_velocities())])
    return terms


def _forward_acceleration(terms, tau):
    """q̈ = M⁻¹ (τ − h) (eq. 2.9 solved for q̈)."""
    return np.linalg.solve(terms.mass_matrix(), tau - terms.h())


def test_rotation_vector_matches_scipy():
    """rotation_vector equals scipy's as_rotvec for random rotations (1e-12), incl. angle ≈ π."""
    rng = np.random.default_rng(0)
    for rpy in list(rng.uniform(-np.pi, np.pi, size=(5, 3))) + [[np.pi - 1e-9, 0.0, 0.0]]:
        R = RotationMatrix(RollPitchYaw(rpy))
        expected = Rotation.from_matrix(R.matrix()).as_rotvec()
        got = rotation_vector(R)
        if np.linalg.norm(expected) > np.pi - 1e-6:  # ±axis·π are the same rotation
            got = got if got @ expected > 0 else -got
        np.testing.assert_allclose(got, expected, atol=1e-9)


def test_position_task_kinematics(lwr):
    """ẋ = J q̇ matches the finite difference of x along q̇ (1e-6); J̇q̇ likewise."""
    rng = np.random.default_rng(1)
    terms = _terms(lwr, rng)
    task = CartesianPositionTask(
        "ee", lwr.plant, lwr.frames["ee"].name(), axes="xz", kp=100.0, kd=20.0
    )
    state = task.Evaluate(terms, np.zeros(2), np.zeros(2), np.zeros(2))
    q, v, h = terms.q(), terms.v(), 1e-6
    x = lambda qq: (terms.set_state(np.r_[qq, v]), task.Evaluate(terms, *[np.zeros(2)] * 3))[1]  # noqa: E731
    plus, minus = x(q + h * v), x(q - h * v)
    np.testing.assert_allclose(state.xdot, (plus.x - minus.x) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(state.Jdot_v, (plus.xdot - minus.xdot) / (2 * h), atol=1e-6)
    assert state.J.shape == (2, 7) and state.dim == 2


def test_eq_2_13_realizes_the_commanded_task_acceleration(lwr):
    """τ = Jᵀ F (eq. 2.13) makes J q̈ + J̇ q̇ = ẍ_des + K x̃ + D x̃̇ under the true dynamics (1e-8)."""
    rng = np.random.default_rng(2)
    terms = _terms(lwr, rng)
    task = CartesianPositionTask("ee", lwr.plant, lwr.frames["ee"].name(), kp=50.0, kd=10.0)
    state = task.Evaluate(terms, rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
    M_inv = linalg.inv_spd(terms.mass_matrix())
    tau = task_torque(state, operational_space_force(state, M_inv, terms.h()))
    qdd = _forward_acceleration(terms, tau)
    np.testing.assert_allclose(
        state.J @ qdd + state.Jdot_v, state.acceleration_command(), atol=1e-8
    )
    # eq. 4.29: the induced task acceleration is the same number.
    np.testing.assert_allclose(
        induced_task_acceleration(state, M_inv, tau - terms.h()),
        state.J @ qdd + state.Jdot_v,
        atol=1e-8,
    )


def test_eq_2_16_impedance_behaviour(lwr):
    """With τ = Jᵀ F (eq. 2.16) and Λ_des = Λ: Λ (ẍ − ẍ_des) = K x̃ + D x̃̇ (1e-8)."""
    rng = np.random.default_rng(3)
    terms = _terms(lwr, rng)
    task = CartesianPositionTask("ee", lwr.plant, lwr.frames["ee"].name(), kp=300.0, kd=30.0)
    state = task.Evaluate(terms, rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
    M_inv = linalg.inv_spd(terms.mass_matrix())
    Lambda = task_inertia(state.J, M_inv)
    np.testing.assert_allclose(Lambda, np.linalg.inv(state.J @ M_inv @ state.J.T), rtol=1e-9)
    tau = task_torque(state, impedance_force(state, M_inv, terms.h(), Lambda))
    xdd = state.J @ _forward_acceleration(terms, tau) + state.Jdot_v
    np.testing.assert_allclose(
        Lambda @ (xdd - state.a_des), state.kp * state.error + state.kd * state.error_dot, atol=1e-8
    )


def test_orientation_task_jacobian_and_error(lwr):
    """Orientation task: J ω rows equal Drake's angular velocity; zero error at the reference."""
    rng = np.random.default_rng(4)
    terms = _terms(lwr, rng)
    frame_name = lwr.frames["ee"].name()
    task = CartesianOrientationTask("ee_rot", lwr.plant, frame_name)
    R = terms.pose(lwr.frames["ee"]).rotation()
    quat = R.ToQuaternion().wxyz()
    state = task.Evaluate(terms, quat, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(state.error, np.zeros(3), atol=1e-12)
    V = lwr.frames["ee"].CalcSpatialVelocityInWorld(terms.context)
    np.testing.assert_allclose(state.xdot, V.rotational(), atol=1e-12)
    R_des = RotationMatrix(RollPitchYaw(0.1, 0.2, -0.3)).multiply(R)
    state = task.Evaluate(terms, R_des.ToQuaternion().wxyz(), np.zeros(3), np.zeros(3))
    expected = Rotation.from_matrix(R_des.matrix() @ R.matrix().T).as_rotvec()
    np.testing.assert_allclose(state.error, expected, atol=1e-12)


def test_posture_task_and_bad_configs(lwr):
    """Posture task on joints (1, 3): selection Jacobian, errors; bad axes/joints/gains raise."""
    rng = np.random.default_rng(5)
    terms = _terms(lwr, rng)
    task = PostureTask("posture", lwr.plant, joints=[1, 3], kp=[10.0, 20.0], kd=5.0)
    state = task.Evaluate(terms, np.zeros(2), np.zeros(2), np.zeros(2))
    np.testing.assert_array_equal(state.J, np.eye(7)[[1, 3]])
    np.testing.assert_allclose(state.error, -terms.q()[[1, 3]])
    with pytest.raises(ConfigError, match="axes"):
        CartesianPositionTask("ee", lwr.plant, lwr.frames["ee"].name(), axes="xw")
    with pytest.raises(ConfigError, match="joint indices"):
        PostureTask("posture", lwr.plant, joints=[9])
    with pytest.raises(ConfigError, match="gain"):
        PostureTask("posture", lwr.plant, kp=[1.0, 2.0])
    anymal = models.load("anymal")
    with pytest.raises(ConfigError, match="floating base"):
        PostureTask("posture", anymal.plant)
    with pytest.raises(ConfigError, match="1-DoF joints"):
        PostureTask("posture", anymal.plant, joints=[0, 7])  # 0 is a floating-base velocity
    legs = PostureTask("legs", anymal.plant, joints=range(6, 18))
    assert legs.q_indices.min() == 7  # quaternion (4) + position (3) come first


def test_tasks_evaluate_under_autodiff(lwr):
    """Every task evaluates on an AutoDiffXd plant with the float values (1e-12), zero error too."""
    from pydrake.autodiffutils import ExtractValue, InitializeAutoDiff

    rng = np.random.default_rng(6)
    plant_ad = lwr.plant.ToAutoDiffXd()
    terms_f = _terms(lwr, rng)
    x = np.r_[terms_f.q(), terms_f.v()]
    terms_ad = ModelTerms(plant_ad, plant_ad.CreateDefaultContext())
    terms_ad.set_state(InitializeAutoDiff(x).reshape(-1))
    name = lwr.frames["ee"].name()
    quat = terms_f.pose(lwr.frames["ee"]).rotation().ToQuaternion().wxyz()
    cases = [
        (CartesianPositionTask, {"frame_name": name}, [rng.normal(size=3)] * 3),
        (CartesianOrientationTask, {"frame_name": name}, [quat, np.zeros(3), np.zeros(3)]),
        (PostureTask, {}, [rng.normal(size=7)] * 3),
    ]
    for cls, kwargs, reference in cases:
        state_f = cls("t", lwr.plant, **kwargs).Evaluate(terms_f, *reference)
        state_ad = cls("t", plant_ad, **kwargs).Evaluate(terms_ad, *reference)
        for field in ("J", "Jdot_v", "error", "error_dot"):
            value = np.asarray(ExtractValue(getattr(state_ad, field)), dtype=float)
            np.testing.assert_allclose(
                value.reshape(getattr(state_f, field).shape), getattr(state_f, field), atol=1e-12
            )
