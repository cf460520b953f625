"""Tests of the planar2/3/4 (models/planar.py) and coman_upper (models/coman.py) models."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import DiagramBuilder

from primo import models
from primo.systems.core.errors import ConfigError

G = 9.81  # [m/s²] Drake's default gravity magnitude

# name → (nq, total mass [kg], link lengths [m] or None)
EXPECTED = {
    "planar2": (2, 2.0, (1.0, 1.0)),
    "planar3": (3, 1.0, (1 / 3, 1 / 3, 1 / 3)),
    "planar4": (4, 12.0, (0.5, 0.5, 0.5, 0.5)),
    # Sum of the source file's link masses (see models/coman.py): pelvis, waist, torso, 2 arms.
    "coman_upper": (
        11,
        1.81087 + 0.545888 + 0.753984 + 6.36172 + 2 * (0.567822 + 0.776838 + 1.04623 + 0.896069),
        None,
    ),
}
# models/sdf.py writes numbers with 10 significant digits, so 1/3 m and 1/3 kg are stored as
# 0.3333333333: planar3's lengths and mass can only match to ~1e-10.
ARM_JOINTS = ("RShSag", "RShLat", "RShYaw", "RElbj")
EXACT_TOL = {"planar2": 1e-12, "planar3": 1e-9, "planar4": 1e-12, "coman_upper": 1e-12}


def _joints(plant):
    joints = [plant.get_joint(i) for i in plant.GetJointIndices()]
    return [joint for joint in joints if joint.num_velocities() > 0]


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_sizes_and_mass(name):
    """Nq = nv = nu (every joint actuated) and the total mass match the documented numbers."""
    robot = models.load(name)
    plant = robot.plant
    nq, mass, _ = EXPECTED[name]
    assert (plant.num_positions(), plant.num_velocities(), plant.num_actuators()) == (nq, nq, nq)
    context = plant.CreateDefaultContext()
    assert plant.CalcTotalMass(context) == pytest.approx(mass, abs=EXACT_TOL[name])
    assert robot.default_q.shape == (nq,)


@pytest.mark.parametrize("name", ["planar2", "planar3", "planar4"])
def test_planar_tip_distance_at_zero(name):
    """At q = 0 the tip is at the sum of the link lengths from the base (stretched arm)."""
    robot = models.load(name)
    plant = robot.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.zeros(plant.num_positions()))
    p_WTip = robot.frame("tip").CalcPoseInWorld(context).translation()
    assert np.linalg.norm(p_WTip) == pytest.approx(sum(EXPECTED[name][2]), abs=EXACT_TOL[name])


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_limits_on_every_actuated_joint(name):
    """Each actuated joint has finite position (not planar3 joint 1), velocity, effort limits."""
    plant = models.load(name).plant
    for actuator_index in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(actuator_index)
        joint = actuator.joint()
        assert actuator.effort_limit() > 0 and np.isfinite(actuator.effort_limit())
        assert np.all(np.isfinite(joint.velocity_upper_limits()))
        assert np.all(joint.velocity_upper_limits() > 0)
        assert np.all(joint.velocity_lower_limits() == -joint.velocity_upper_limits())
        continuous = name == "planar3" and joint.name() == "joint1"
        lower, upper = joint.position_lower_limits(), joint.position_upper_limits()
        finite = np.isfinite(lower) & np.isfinite(upper)
        assert np.all(finite) != continuous, joint.name()
    assert plant.num_actuators() == len(_joints(plant))


def test_planar3_limits_match_thesis():
    """planar3: joint 1 continuous, joints 2-3 ±π, velocity limits 2 rad/s (thesis Sec. 3.2)."""
    plant = models.load("planar3").plant
    joint1 = plant.GetJointByName("joint1")
    assert joint1.position_lower_limits()[0] == -np.inf
    assert joint1.position_upper_limits()[0] == np.inf
    for name in ("joint2", "joint3"):
        joint = plant.GetJointByName(name)
        assert joint.position_lower_limits()[0] == pytest.approx(-np.pi, abs=1e-9)
        assert joint.position_upper_limits()[0] == pytest.approx(np.pi, abs=1e-9)
    np.testing.assert_array_equal(plant.GetVelocityUpperLimits(), [2.0, 2.0, 2.0])


@pytest.mark.parametrize("name", sorted(EXPECTED))
@pytest.mark.parametrize("with_builder", [False, True])
def test_loading_is_warning_free(name, with_builder, caplog, capfd):
    """Loading (standalone, or in a builder with a 1 ms step) logs no warning, prints nothing."""
    capfd.readouterr()
    with caplog.at_level(logging.WARNING):
        if with_builder:
            models.load(name, builder=DiagramBuilder(), time_step=1e-3)
        else:
            models.load(name)
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []
    assert capfd.readouterr().err == ""


def _tip_jacobian_xy(robot, q):
    plant = robot.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    world = plant.world_frame()
    J = plant.CalcJacobianTranslationalVelocity(
        context, JacobianWrtVariable.kV, robot.frame("tip"), np.zeros(3), world, world
    )
    return J[:2]


def test_planar2_jacobian_matches_thesis_sec_4_2():
    """planar2 tip Jacobian at q = (π/12, π/3): thesis' Jx, Jy (±0.01), closed form (1e-12)."""
    robot = models.load("planar2")
    q = np.array([np.pi / 12, np.pi / 3])
    J = _tip_jacobian_xy(robot, q)
    np.testing.assert_allclose(J, [[-1.22, -0.97], [1.22, 0.26]], atol=0.01)
    s1, s12, c1, c12 = np.sin(q[0]), np.sin(q.sum()), np.cos(q[0]), np.cos(q.sum())
    np.testing.assert_allclose(J, [[-s1 - s12, -s12], [c1 + c12, c12]], atol=1e-12)


def test_planar2_jacobian_closed_form_random():
    """planar2 tip Jacobian equals the closed form at seeded random q (1e-12)."""
    robot = models.load("planar2")
    rng = np.random.default_rng(42)
    for q in rng.uniform(-np.pi, np.pi, size=(5, 2)):
        s1, s12, c1, c12 = np.sin(q[0]), np.sin(q.sum()), np.cos(q[0]), np.cos(q.sum())
        expected = [[-s1 - s12, -s12], [c1 + c12, c12]]
        np.testing.assert_allclose(_tip_jacobian_xy(robot, q), expected, atol=1e-12)


def test_planar2_gravity_does_no_work():
    """planar2 moves in the horizontal plane: its gravity torques vanish at seeded random q."""
    plant = models.load("planar2").plant
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(3)
    for q in rng.uniform(-np.pi, np.pi, size=(5, 2)):
        plant.SetPositions(context, q)
        np.testing.assert_allclose(plant.CalcGravityGeneralizedForces(context), 0.0, atol=1e-12)


def _planar4_points(q, length=0.5):
    """Joint positions and link midpoints (y, z) of planar4: zero up, angles towards -y."""
    phi = np.cumsum(q)
    d = np.stack([-np.sin(phi), np.cos(phi)], axis=1)
    joints = np.vstack([np.zeros(2), np.cumsum(length * d, axis=0)])
    return joints, joints[:-1] + 0.5 * length * d


def test_planar4_com_at_q0_matches_point_masses():
    """planar4 CoM at the thesis' q0 is the mean of the four 3 kg link-midpoint masses (1e-9)."""
    robot = models.load("planar4")
    plant = robot.plant
    q0 = np.array([1.15, 0.85, 0.5, 0.6])
    np.testing.assert_array_equal(robot.default_q, q0)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q0)
    joints, midpoints = _planar4_points(q0)
    p_WCm = plant.CalcCenterOfMassPositionInWorld(context)
    np.testing.assert_allclose(p_WCm, [0.0, *midpoints.mean(axis=0)], atol=1e-9)
    p_WTip = robot.frame("tip").CalcPoseInWorld(context).translation()
    p_WB = robot.frame("link2_end").CalcPoseInWorld(context).translation()
    np.testing.assert_allclose(p_WTip, [0.0, *joints[4]], atol=1e-12)
    np.testing.assert_allclose(p_WB, [0.0, *joints[2]], atol=1e-12)


def test_planar4_position_limit_option():
    """planar4's joint limits follow the position_limit option; a bad value is a ConfigError."""
    plant = models.load("planar4", position_limit=2.5).plant
    np.testing.assert_allclose(plant.GetPositionUpperLimits(), 2.5)
    np.testing.assert_allclose(plant.GetPositionLowerLimits(), -2.5)
    with pytest.raises(ConfigError, match="position_limit"):
        models.load("planar4", position_limit=-1.0)


def test_planar4_effort_limit_option():
    """planar4's effort limits follow effort_limit (default 1000 N·m); a bad value: ConfigError."""
    np.testing.assert_allclose(models.load("planar4").plant.GetEffortUpperLimits(), 1000.0)
    plant = models.load("planar4", effort_limit=5000.0).plant
    np.testing.assert_allclose(plant.GetEffortUpperLimits(), 5000.0)
    np.testing.assert_allclose(plant.GetEffortLowerLimits(), -5000.0)
    for bad in (0.0, float("inf")):
        with pytest.raises(ConfigError, match="effort_limit"):
            models.load("planar4", effort_limit=bad)


def test_planar3_gravity_torques_closed_form():
    """planar3 gravity forces equal -∂V/∂q of three midpoint masses at seeded random q (1e-9)."""
    plant = models.load("planar3").plant
    context = plant.CreateDefaultContext()
    m, length = 1 / 3, 1 / 3
    rng = np.random.default_rng(7)
    for q in rng.uniform(-np.pi, np.pi, size=(10, 3)):
        plant.SetPositions(context, q)
        phi = np.cumsum(q)
        # z of CoM i = Σ_{j<i} l sin φ_j + l/2 sin φ_i; ∂φ_j/∂q_k = 1 for j ≥ k.
        tau = np.zeros(3)
        for k in range(3):
            for i in range(k, 3):
                dz = sum(length * np.cos(phi[j]) for j in range(k, i))
                dz += 0.5 * length * np.cos(phi[i])
                tau[k] -= m * G * dz
        np.testing.assert_allclose(plant.CalcGravityGeneralizedForces(context), tau, atol=1e-9)


def test_coman_documented_lengths():
    """coman_upper at q = 0: pelvis height, shoulder half-width, upper arm and forearm lengths."""
    robot = models.load("coman_upper")
    plant = robot.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.zeros(11))

    def p(frame_name):
        return plant.GetFrameByName(frame_name).CalcPoseInWorld(context).translation()

    np.testing.assert_allclose(
        robot.frame("pelvis").CalcPoseInWorld(context).translation(), [0, 0, 0.521], atol=1e-12
    )
    assert p("RShr")[1] == pytest.approx(-0.1558, abs=1e-12)
    assert p("LShr")[1] == pytest.approx(0.1558, abs=1e-12)
    assert p("RShp")[2] - p("DWL")[2] == pytest.approx(0.205208, abs=1e-12)
    assert np.linalg.norm(p("RElb") - p("RShr")) == pytest.approx(np.hypot(0.015, 0.18), abs=1e-12)
    ee = robot.frame("ee").CalcPoseInWorld(context).translation()
    assert np.linalg.norm(ee - p("RElb")) == pytest.approx(np.hypot(0.015, 0.19468), abs=1e-12)
    # At q = 0 both arms hang straight down: the tip is below the elbow.
    assert ee[2] < p("RElb")[2] < p("RShr")[2]


def test_coman_frames_and_default_posture():
    """coman_upper: r_forearm_com is RElb's CoM, default_q within limits, arm Jacobian full rank."""
    robot = models.load("coman_upper")
    plant = robot.plant
    assert set(robot.frames) >= {"ee", "r_forearm_com", "torso"}
    assert robot.frame("torso").body().name() == "DWYTorso"
    q = robot.default_q
    assert np.all(q > plant.GetPositionLowerLimits()) and np.all(q < plant.GetPositionUpperLimits())
    context = plant.CreateDefaultContext()
    np.testing.assert_array_equal(plant.GetPositions(context), q)
    body = plant.GetBodyByName("RElb")
    p_WCom = (
        body.body_frame()
        .CalcPoseInWorld(context)
        .multiply(body.CalcCenterOfMassInBodyFrame(context))
    )
    np.testing.assert_allclose(
        robot.frame("r_forearm_com").CalcPoseInWorld(context).translation(), p_WCom, atol=1e-12
    )
    world = plant.world_frame()
    J = plant.CalcJacobianTranslationalVelocity(
        context, JacobianWrtVariable.kV, robot.frame("ee"), np.zeros(3), world, world
    )
    arm = [plant.GetJointByName(n).velocity_start() for n in ARM_JOINTS]
    assert np.linalg.svd(J[:, arm], compute_uv=False).min() > 0.02
    # Only the right-arm and waist joints move the right forearm tip.
    left = [plant.GetJointByName("L" + n[1:]).velocity_start() for n in ARM_JOINTS]
    np.testing.assert_allclose(J[:, left], 0.0, atol=1e-15)


def test_coman_arms_are_mirror_images():
    """coman_upper at the symmetric default posture: tips mirror in y; CoM y from the trunk only."""
    robot = models.load("coman_upper")
    plant = robot.plant
    context = plant.CreateDefaultContext()
    right = robot.frame("ee").CalcPoseInWorld(context).translation()
    left = robot.frame("l_ee").CalcPoseInWorld(context).translation()
    np.testing.assert_allclose(left, right * [1, -1, 1], atol=1e-12)
    masses = {
        "base_link": -0.0006165 * 1.81087,
        "DWL": -0.00976503 * 0.545888,
        "DWS": 0.00335752 * 0.753984,
        "DWYTorso": 1.8286e-05 * 6.36172,
    }
    # Mirrored arms cancel in y: the CoM y comes from the pelvis, waist and torso CoMs only.
    expected_y = sum(masses.values()) / EXPECTED["coman_upper"][1]
    assert plant.CalcCenterOfMassPositionInWorld(context)[1] == pytest.approx(expected_y, abs=1e-12)


def test_coman_damping_option():
    """coman_upper damping option sets every joint's damping; a negative value is a ConfigError."""
    plant = models.load("coman_upper", damping=3.0).plant
    for joint in _joints(plant):
        np.testing.assert_array_equal(joint.default_damping_vector(), [3.0])
    with pytest.raises(ConfigError, match="damping"):
        models.load("coman_upper", damping=-1.0)
