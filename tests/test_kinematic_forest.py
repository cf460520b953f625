"""The numba kinematic forest (CRBA M, RNEA h, point J, J̇v, poses) against Drake's own results.

Tolerances: every comparison is ``|ours − Drake| ≤ 1e-10 · max(1, max|Drake|)`` per quantity
(M, h, each point's J, J̇v, R, p), over seeded random states.
"""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    BallRpyJoint,
    FixedOffsetFrame,
    ForceElementIndex,
    JacobianWrtVariable,
    MultibodyForces,
    PrismaticJoint,
    QuaternionFloatingJoint,
    RevoluteJoint,
    RpyFloatingJoint,
    SpatialInertia,
    UniformGravityFieldElement,
    UniversalJoint,
    WeldJoint,
)

from primo import models
from primo.models.lwr_hand import FINGERTIP_CONTACT_OFFSET as FINGERTIP_POINT
from primo.systems.core.errors import ModelError
from primo.systems.dynamics.forest_kernels import (
    forest_dynamics_kernel,
    forest_points_kernel,
    free_body_pose_kernel,
)
from primo.systems.dynamics.forest_layout import FLOATING, JOINT_TYPE, Q_INDEX, RPY_FLOATING
from primo.systems.dynamics.forest_topology import UnsupportedForestError
from primo.systems.dynamics.kinematic_forest import KinematicForest

RTOL = 1e-10  # relative to max(1, max|Drake|) of each compared quantity
KV = JacobianWrtVariable.kV


def _close(ours, drake, what):
    scale = max(1.0, float(np.max(np.abs(drake))) if np.size(drake) else 1.0)
    error = float(np.max(np.abs(np.asarray(ours) - np.asarray(drake)))) if np.size(drake) else 0
    assert error <= RTOL * scale, f"{what}: max error {error:.3e} (scale {scale:.3g})"


def _check_points_vs_drake(plant, context, frames, offsets, v, p_WP, v_WP, R_WF):
    """Points' p_WP, R_WF, v_WP (forest_points_kernel) vs Drake's poses, J v and shifted V_WB."""
    W = plant.world_frame()
    for k, (frame, p_FP) in enumerate(zip(frames, offsets)):
        X_WF = frame.CalcPoseInWorld(context)
        _close(p_WP[k], X_WF @ p_FP, "p_WP")
        _close(R_WF[k], X_WF.rotation().matrix(), "R_WF")
        J = plant.CalcJacobianTranslationalVelocity(context, KV, frame, p_FP, W, W)
        _close(v_WP[k], J @ v, "v_WP vs J v")
        body = frame.body()
        V_WB = plant.EvalBodySpatialVelocityInWorld(context, body)
        p_BoP_W = X_WF @ p_FP - body.EvalPoseInWorld(context).translation()
        _close(v_WP[k], V_WB.Shift(p_BoP_W).translational(), "v_WP vs shifted V_WB")


def _random_state(forest, q0, rng, spread=1.0, quaternion_norm=1.0):
    """A random (q, v): 1-DoF joints ± spread around q0, v ~ N(0, 1).

    Free bodies and quaternion floating bases get random quaternions of norm
    ``quaternion_norm`` and positions shifted by N(0, 0.1²) (bases: N(0, 1)); rpy bases random
    angles (|pitch| < 1.3) and positions shifted by N(0, 1).
    """
    q = np.array(q0, dtype=float)
    kinds = forest.nodes_i[1:, JOINT_TYPE]
    q_one_dof = forest.nodes_i[1:, Q_INDEX][kinds < FLOATING]
    q[q_one_dof] += rng.uniform(-spread, spread, q_one_dof.size)
    quaternion_bases = forest.nodes_i[1:, Q_INDEX][kinds == FLOATING]
    for start, scale in [(s, 0.1) for s in forest.free_position_starts] + [
        (s, 1.0) for s in quaternion_bases
    ]:
        quaternion = rng.normal(size=4)
        q[start : start + 4] = quaternion_norm * quaternion / np.linalg.norm(quaternion)
        q[start + 4 : start + 7] += rng.normal(scale=scale, size=3)
    for start in forest.nodes_i[1:, Q_INDEX][kinds == RPY_FLOATING]:  # pitch away from ±π/2
        q[start : start + 3] = rng.uniform([-np.pi, -1.3, -np.pi], [np.pi, 1.3, np.pi])
        q[start + 3 : start + 6] += rng.normal(size=3)
    return q, rng.normal(size=forest.nv)


def _compare_with_drake(plant, forest, frames, offsets, q, v):
    """Checks M, h (forest DoFs), J, J̇v (all columns) and X_WP of every point against Drake."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    points = forest.points(frames, offsets)
    out = forest.dynamics(q, v, points)
    fv = forest.forest_velocities
    M = plant.CalcMassMatrix(context)
    h = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    _close(out.M[np.ix_(fv, fv)], M[np.ix_(fv, fv)], "M")
    _close(out.h[fv], h[fv], "h")
    W = plant.world_frame()
    for k, (frame, p_FP) in enumerate(zip(frames, offsets)):
        name = frame.scoped_name().get_full()
        J = plant.CalcJacobianTranslationalVelocity(context, KV, frame, p_FP, W, W)
        Jdot_v = plant.CalcBiasTranslationalAcceleration(context, KV, frame, p_FP, W, W)
        X_WF = frame.CalcPoseInWorld(context)
        _close(out.J[3 * k : 3 * k + 3], J, f"J of {name}")
        _close(out.Jdot_v[3 * k : 3 * k + 3], Jdot_v.ravel(), f"J̇v of {name}")
        _close(out.X_WP[k, :, :3], X_WF.rotation().matrix(), f"R_WF of {name}")
        _close(out.X_WP[k, :, 3], X_WF @ np.asarray(p_FP, float), f"p_WP of {name}")


@pytest.mark.parametrize("fingertip", ["sphere", "plate"])
def test_lwr_hand_matches_drake(fingertip):
    """lwr_hand (box): M, h, J, J̇v, X_WP of the 4 fingertip points + random points = Drake's."""
    model = models.load("lwr_hand", obj="box", fingertip=fingertip)
    plant = model.plant
    forest = KinematicForest.from_plant(plant)
    assert forest.free_velocity_starts == [28] and forest.forest_velocities.size == 28
    rng = np.random.default_rng(7)
    tips = [model.frame(f"arm{i}.fingertip") for i in range(4)]
    extra = [model.frame("arm1.ee"), plant.GetFrameByName("link3", model.instances["arm2"])]
    table = plant.GetBodyByName("table").body_frame()  # a world-static point: J = 0, J̇v = 0
    frames = tips + extra + [table]
    for _ in range(20):
        offsets = [FINGERTIP_POINT] * 4 + list(rng.uniform(-0.2, 0.2, (3, 3)))
        q, v = _random_state(forest, model.default_q, rng)
        _compare_with_drake(plant, forest, frames, offsets, q, v)


def test_free_dof_entries_untouched():
    """The kernel leaves the free DoFs' rows/columns of M and h as they were, zeroes J's."""
    model = models.load("lwr_hand")
    forest = KinematicForest.from_plant(model.plant)
    points = forest.points([model.frame("arm0.fingertip")], [FINGERTIP_POINT])
    rng = np.random.default_rng(3)
    q, v = _random_state(forest, model.default_q, rng)
    nv, s = forest.nv, forest.free_velocity_starts[0]
    M, h, J = np.full((nv, nv), 7.0), np.full(nv, 7.0), np.full((3, nv), 7.0)
    Jdot_v, X_WP = np.zeros(3), np.zeros((1, 3, 4))
    forest_dynamics_kernel(
        *forest.arrays, q, v, points.bodies, points.p_BP, points.R_BF, M, h, J, Jdot_v, X_WP
    )
    assert np.all(M[s : s + 6, :] == 7.0) and np.all(M[:, s : s + 6] == 7.0)
    assert np.all(h[s : s + 6] == 7.0)
    assert np.all(J[:, s : s + 6] == 0.0)
    # cross-arm blocks are written as zero (separate trees do not couple)
    assert np.all(M[0:7, 7:28] == 0.0)
    free = set(range(s, s + 6))
    assert sorted(set(forest.forest_velocities) | free) == list(range(nv))


@pytest.mark.parametrize("name", ["lwr", "planar3", "lwr11"])
def test_serial_chains_match_drake(name):
    """Single serial chains (lwr, planar3, lwr11) are supported and match Drake (10 states)."""
    model = models.load(name)
    forest = KinematicForest.from_plant(model.plant)
    assert forest.free_velocity_starts == [] and forest.forest_velocities.size == forest.nv
    rng = np.random.default_rng(11)
    frames = list(model.frames.values())
    for _ in range(10):
        offsets = list(rng.uniform(-0.3, 0.3, (len(frames), 3)))
        q, v = _random_state(forest, model.default_q, rng)
        _compare_with_drake(model.plant, forest, frames, offsets, q, v)


def _inertia(mass, rng):
    """A valid spatial inertia with an off-center CoM (a box with random sizes)."""
    lx, ly, lz = rng.uniform(0.05, 0.3, 3)
    central = SpatialInertia.SolidBoxWithMass(mass, lx, ly, lz)
    return central.Shift(-rng.uniform(-0.1, 0.1, 3))


def _pose(rng):
    return RigidTransform(RollPitchYaw(rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-0.3, 0.3, 3))


def _tiny_plant(rng, *, second="revolute", damping=0.0, rotor=(0.0, 1.0)):
    """World -prismatic-> A -(second)-> B -weld-> C, tilted axes and offset joint frames.

    Returns the finalized plant and the frames [A, B, C, offset frame on C].
    """
    plant = MultibodyPlant(0.0)
    A = plant.AddRigidBody("A", _inertia(1.5, rng))
    B = plant.AddRigidBody("B", _inertia(0.8, rng))
    C = plant.AddRigidBody("C", _inertia(0.3, rng))

    def offset(name, body):
        return plant.AddFrame(FixedOffsetFrame(name, body.body_frame(), _pose(rng)))

    axis = rng.normal(size=3)
    slider = plant.AddJoint(
        PrismaticJoint("slider", offset("W_F", plant.world_body()), offset("A_M", A), axis)
    )
    F_B, M_B = offset("A_F", A), offset("B_M", B)
    if second == "revolute":
        second_joint = plant.AddJoint(
            RevoluteJoint("hinge", F_B, M_B, rng.normal(size=3), damping=damping)
        )
    elif second == "ball":
        second_joint = plant.AddJoint(BallRpyJoint("ball", F_B, M_B))
    else:
        second_joint = plant.AddJoint(UniversalJoint("cardan", F_B, M_B))
    plant.AddJoint(WeldJoint("glue", offset("B_F", B), offset("C_M", C), _pose(rng)))
    offset("tool", C)
    if second == "revolute":
        for joint in (slider, second_joint):
            actuator = plant.AddJointActuator(f"{joint.name()}_motor", joint)
            actuator.set_default_rotor_inertia(rotor[0])
            actuator.set_default_gear_ratio(rotor[1])
    plant.Finalize()
    frames = [A.body_frame(), B.body_frame(), C.body_frame(), plant.GetFrameByName("tool")]
    return plant, frames


def test_prismatic_revolute_weld_chain_matches_drake():
    """A prismatic joint with a revolute child and a welded body (tilted axes) matches Drake."""
    rng = np.random.default_rng(5)
    for _ in range(5):
        plant, frames = _tiny_plant(rng)
        forest = KinematicForest.from_plant(plant)
        assert forest.num_nodes == 3  # world, A, B (+ C merged)
        for _ in range(4):
            q, v = rng.uniform(-1.5, 1.5, 2), rng.normal(size=2)
            offsets = list(rng.uniform(-0.2, 0.2, (len(frames), 3)))
            _compare_with_drake(plant, forest, frames, offsets, q, v)


def test_reflected_rotor_inertia_is_in_M():
    """Actuator reflected inertia ρ·g² is added to M's diagonal exactly as Drake's M has it."""
    rng = np.random.default_rng(8)
    plant, frames = _tiny_plant(rng, rotor=(0.02, 7.0))
    forest = KinematicForest.from_plant(plant)
    q, v = rng.uniform(-1, 1, 2), rng.normal(size=2)
    _compare_with_drake(plant, forest, frames, [np.zeros(3)] * len(frames), q, v)
    plain = KinematicForest.from_plant(_tiny_plant(np.random.default_rng(8))[0])
    points = forest.points(frames[:1])
    difference = forest.dynamics(q, v, points).M - plain.dynamics(q, v, points).M
    np.testing.assert_allclose(difference, np.diag([0.02 * 49.0] * 2), atol=1e-12)


def test_damping_refused_by_default_and_exact_when_included():
    """Joint damping: refused (naming the joint) by default; with include_damping h += D v."""
    rng = np.random.default_rng(9)
    plant, frames = _tiny_plant(rng, damping=0.7)
    with pytest.raises(UnsupportedForestError, match="hinge") as info:
        KinematicForest.from_plant(plant)
    assert "hinge" in info.value.element
    forest = KinematicForest.from_plant(plant, include_damping=True)
    context = plant.CreateDefaultContext()
    q, v = rng.uniform(-1, 1, 2), rng.normal(size=2)
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    # Inverse dynamics at v̇ = 0 with Drake's force elements (gravity on the bodies, damping
    # −D v as generalized forces): C v − τ_g + D v.
    forces = MultibodyForces(plant)
    plant.CalcForceElementsContribution(context, forces)
    h_damped = plant.CalcInverseDynamics(context, np.zeros(2), forces)
    h_plain = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    np.testing.assert_allclose(h_damped - h_plain, [0.0, 0.7 * v[1]], atol=1e-12)
    _close(forest.dynamics(q, v, forest.points(frames)).h, h_damped, "h with damping")


@pytest.mark.parametrize("second, joint_name", [("ball", "ball"), ("universal", "cardan")])
def test_ball_and_universal_joints_refused(second, joint_name):
    """A ball or universal joint raises UnsupportedForestError naming that joint."""
    plant, _ = _tiny_plant(np.random.default_rng(1), second=second)
    with pytest.raises(UnsupportedForestError, match=joint_name) as info:
        KinematicForest.from_plant(plant)
    assert joint_name in info.value.element and isinstance(info.value, ModelError)


FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")


@pytest.mark.parametrize("name", ["anymal", "anymal_ramp"])
def test_anymal_floating_base_matches_drake(name):
    """ANYmal (one FLOATING node): M, h, J, J̇v, X_WP of 4 feet + a base point = Drake's."""
    model = models.load(name)
    plant = model.plant
    forest = KinematicForest.from_plant(plant)
    assert forest.free_velocity_starts == [] and forest.floating_velocity_starts == [0]
    assert sorted(forest.forest_velocities) == list(range(plant.num_velocities()))
    assert forest.num_nodes == 14 and forest.nodes_i[1, JOINT_TYPE] == FLOATING  # base + 12
    frames = [model.frame(foot) for foot in FEET] + [model.frame("base")]
    rng = np.random.default_rng(17)
    for k in range(20):
        offsets = [np.zeros(3)] * 4 + [rng.uniform(-0.3, 0.3, 3)]
        norm = 1.2 if k % 4 == 3 else 1.0
        q, v = _random_state(forest, model.default_q, rng, spread=0.5, quaternion_norm=norm)
        _compare_with_drake(plant, forest, frames, offsets, q, v)


def test_anymal_far_from_the_origin_matches_drake():
    """ANYmal 1 km from Wo: all terms still = Drake's (the base's tree is computed at Wo)."""
    model = models.load("anymal")
    forest = KinematicForest.from_plant(model.plant)
    frames = [model.frame(foot) for foot in FEET] + [model.frame("base")]
    rng = np.random.default_rng(19)
    for _ in range(5):
        q, v = _random_state(forest, model.default_q, rng, spread=0.5)
        direction = rng.normal(size=3)
        q[4:7] = 1000.0 * direction / np.linalg.norm(direction)  # [m]
        offsets = [np.zeros(3)] * 4 + [rng.uniform(-0.3, 0.3, 3)]
        _compare_with_drake(model.plant, forest, frames, offsets, q, v)
        points = forest.points(frames, offsets)  # the points kernel shifts p_WP back as well
        p_WP = forest.kinematics(q, v, points)[0]
        np.testing.assert_allclose(p_WP, forest.dynamics(q, v, points).X_WP[:, :, 3], atol=1e-12)


def test_anymal_spatial_terms_and_base_pose_match_drake():
    """ANYmal: base pose kernel, feet J, J̇v = Drake's spatial Jacobian / bias (translation)."""
    model = models.load("anymal")
    plant = model.plant
    forest = KinematicForest.from_plant(plant)
    context = plant.CreateDefaultContext()
    W = plant.world_frame()
    frames = [model.frame(foot) for foot in FEET]
    points = forest.points(frames)
    rng = np.random.default_rng(23)
    for k in range(10):
        q, v = _random_state(forest, model.default_q, rng, 0.5, 1.2 if k % 2 else 1.0)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        out = forest.dynamics(q, v, points)
        X_WB = np.zeros((3, 4))
        assert free_body_pose_kernel(q, forest.floating_position_starts[0], X_WB) == 0
        _close(X_WB, model.frame("base").CalcPoseInWorld(context).GetAsMatrix34(), "X_WB")
        for b, frame in enumerate(frames):
            J = plant.CalcJacobianSpatialVelocity(context, KV, frame, np.zeros(3), W, W)
            A = plant.CalcBiasSpatialAcceleration(context, KV, frame, np.zeros(3), W, W)
            _close(out.J[3 * b : 3 * b + 3], J[3:], "J vs spatial J")
            _close(out.Jdot_v[3 * b : 3 * b + 3], A.translational(), "J̇v vs spatial bias")


def test_anymal_points_kernel_matches_drake_velocities():
    """forest_points_kernel on ANYmal: p_WP, R_WF, v_WP of the feet and a base point = Drake's."""
    model = models.load("anymal")
    plant = model.plant
    forest = KinematicForest.from_plant(plant)
    context = plant.CreateDefaultContext()
    frames = [model.frame(foot) for foot in FEET] + [model.frame("base")]
    rng = np.random.default_rng(29)
    for k in range(10):
        offsets = [rng.uniform(-0.05, 0.05, 3) for _ in FEET] + [rng.uniform(-0.3, 0.3, 3)]
        q, v = _random_state(forest, model.default_q, rng, 0.5, 1.2 if k % 3 == 2 else 1.0)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        points = forest.points(frames, offsets)
        p_WP, v_WP, R_WF = (np.zeros((5, 3)), np.zeros((5, 3)), np.zeros((5, 3, 3)))
        forest_points_kernel(
            *forest.arrays, q, v, points.bodies, points.p_BP, points.R_BF, p_WP, v_WP, R_WF
        )
        _check_points_vs_drake(plant, context, frames, offsets, v, p_WP, v_WP, R_WF)


def test_anymal_has_no_damping_rotor_inertia_or_other_forces():
    """ANYmal: no joint damping or rotor inertia, gravity only: the default from_plant fits."""
    plant = models.load("anymal").plant
    context = plant.CreateDefaultContext()
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        assert not np.any(np.asarray(joint.GetDampingVector(context))), joint.name()
    for index in plant.GetJointActuatorIndices():
        assert plant.get_joint_actuator(index).calc_reflected_inertia(context) == 0.0
    assert plant.num_force_elements() == 1
    assert isinstance(plant.get_force_element(ForceElementIndex(0)), UniformGravityFieldElement)
    plain = KinematicForest.from_plant(plant)
    damped = KinematicForest.from_plant(plant, include_damping=True)
    np.testing.assert_array_equal(plain.nodes_f, damped.nodes_f)


def _floating_base_plant(
    rng,
    *,
    joint="quaternion",
    parent_offset=False,
    child_offset=False,
    damping=(0.0, 0.0),
    weld_only=False,
    others=False,
):
    """World -(floating)-> base -revolute-> arm -prismatic-> tip, a sensor welded to the base.

    Returns the finalized plant and the frames [base, sensor, arm, tip, offset frame on tip].
    ``weld_only``: only the welded sensor is attached to the base. ``others``: also a pendulum
    hinged to the world (frame appended) and a free box (the caller's DoFs).
    """
    plant = MultibodyPlant(0.0)
    base = plant.AddRigidBody("base", _inertia(4.0, rng))
    sensor = plant.AddRigidBody("sensor", _inertia(0.2, rng))

    def offset(name, body):
        return plant.AddFrame(FixedOffsetFrame(name, body.body_frame(), _pose(rng)))

    F = offset("W_F", plant.world_body()) if parent_offset else plant.world_frame()
    M = offset("base_M", base) if child_offset else base.body_frame()
    kind = QuaternionFloatingJoint if joint == "quaternion" else RpyFloatingJoint
    plant.AddJoint(kind("float", F, M, *damping))
    plant.WeldFrames(base.body_frame(), sensor.body_frame(), _pose(rng))
    frames = [base.body_frame(), sensor.body_frame()]
    if not weld_only:
        arm = plant.AddRigidBody("arm", _inertia(1.0, rng))
        tip = plant.AddRigidBody("tip", _inertia(0.5, rng))
        plant.AddJoint(
            RevoluteJoint("hinge", offset("base_F", base), offset("arm_M", arm), rng.normal(size=3))
        )
        plant.AddJoint(
            PrismaticJoint("slider", offset("arm_F", arm), offset("tip_M", tip), rng.normal(size=3))
        )
        offset("tool", tip)
        frames += [arm.body_frame(), tip.body_frame()]
    if others:
        pendulum = plant.AddRigidBody("pendulum", _inertia(0.7, rng))
        plant.AddJoint(
            RevoluteJoint(
                "pivot", offset("W_pivot", plant.world_body()), pendulum.body_frame(), (0, 1, 0)
            )
        )
        plant.AddRigidBody("box", _inertia(0.9, rng))
    plant.Finalize()
    if not weld_only:
        frames.append(plant.GetFrameByName("tool"))
    if others:
        frames.append(plant.GetFrameByName("pendulum"))
    return plant, frames


@pytest.mark.parametrize("joint, kind", [("quaternion", FLOATING), ("rpy", RPY_FLOATING)])
def test_floating_base_chain_matches_drake(joint, kind):
    """Quaternion / rpy floating base + weld, revolute, prismatic children: all terms = Drake's."""
    rng = np.random.default_rng(31)
    for _ in range(3):
        plant, frames = _floating_base_plant(rng, joint=joint)
        forest = KinematicForest.from_plant(plant)
        assert forest.num_nodes == 4 and forest.nodes_i[1, JOINT_TYPE] == kind
        q0 = plant.GetDefaultPositions()
        for k in range(4):
            q, v = _random_state(forest, q0, rng, 1.5, 0.8 if k % 2 else 1.0)
            offsets = list(rng.uniform(-0.2, 0.2, (len(frames), 3)))
            _compare_with_drake(plant, forest, frames, offsets, q, v)


def test_floating_base_beside_a_fixed_tree_and_a_free_body():
    """Base + world pendulum + free box: forest terms = Drake's, every forest entry written."""
    rng = np.random.default_rng(41)
    plant, frames = _floating_base_plant(rng, others=True)
    forest = KinematicForest.from_plant(plant)
    box_v = plant.GetBodyByName("box").floating_velocities_start_in_v()
    assert forest.free_velocity_starts == [box_v] and forest.num_nodes == 5
    nv, b = plant.num_velocities(), len(frames)
    fv, free = forest.forest_velocities, np.arange(box_v, box_v + 6)
    assert sorted(np.r_[fv, free]) == list(range(nv))
    pendulum_v = plant.GetJointByName("pivot").velocity_start()
    base_tree = np.setdiff1d(fv, [pendulum_v])
    points = forest.points(frames)
    for k in range(4):
        q, v = _random_state(forest, plant.GetDefaultPositions(), rng, 1.5, 1.2 if k else 1.0)
        _compare_with_drake(plant, forest, frames, [np.zeros(3)] * b, q, v)
        M, h, J = np.full((nv, nv), np.nan), np.full(nv, np.nan), np.full((3 * b, nv), np.nan)
        Jdot_v, X_WP = np.full(3 * b, np.nan), np.full((b, 3, 4), np.nan)
        forest_dynamics_kernel(
            *forest.arrays, q, v, points.bodies, points.p_BP, points.R_BF, M, h, J, Jdot_v, X_WP
        )
        out = forest.dynamics(q, v, points)
        np.testing.assert_array_equal(M[np.ix_(fv, fv)], out.M[np.ix_(fv, fv)])
        np.testing.assert_array_equal(h[fv], out.h[fv])
        assert np.all(np.isnan(M[free])) and np.all(np.isnan(M[:, free]))
        assert np.all(np.isnan(h[free])) and np.all(J[:, free] == 0.0)
        assert np.all(M[pendulum_v, base_tree] == 0.0) and np.all(M[base_tree, pendulum_v] == 0.0)
        assert np.all(np.isfinite(J)) and np.all(np.isfinite(Jdot_v)) and np.all(np.isfinite(X_WP))


def test_floating_body_with_welded_attachment_is_a_floating_node():
    """A floating body with only a welded body attached is a FLOATING node matching Drake."""
    rng = np.random.default_rng(2)
    plant, frames = _floating_base_plant(rng, weld_only=True)
    forest = KinematicForest.from_plant(plant)
    assert forest.num_nodes == 2 and forest.free_velocity_starts == []
    for k in range(4):
        q, v = _random_state(forest, plant.GetDefaultPositions(), rng, 1.0, 1.2 if k else 1.0)
        _compare_with_drake(plant, forest, frames, list(rng.uniform(-0.2, 0.2, (2, 3))), q, v)


@pytest.mark.parametrize("where", ["parent_offset", "child_offset"])
def test_floating_base_with_offset_joint_frame_refused(where):
    """A floating base joint on an offset frame (parent or child side) is refused, named."""
    plant, _ = _floating_base_plant(np.random.default_rng(3), **{where: True})
    with pytest.raises(UnsupportedForestError, match="'float'.*(parent|child) frame") as info:
        KinematicForest.from_plant(plant)
    assert "float" in info.value.element


def test_floating_base_damping_refused_by_default_and_exact_when_included():
    """Floating-base damping: refused by default (named); include_damping: h = Drake's."""
    rng = np.random.default_rng(37)
    plant, frames = _floating_base_plant(rng, damping=(0.3, 0.7))
    with pytest.raises(UnsupportedForestError, match="'float'.*damping"):
        KinematicForest.from_plant(plant)
    forest = KinematicForest.from_plant(plant, include_damping=True)
    context = plant.CreateDefaultContext()
    for _ in range(3):
        q, v = _random_state(forest, plant.GetDefaultPositions(), rng)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        forces = MultibodyForces(plant)
        plant.CalcForceElementsContribution(context, forces)
        h_damped = plant.CalcInverseDynamics(context, np.zeros(plant.num_velocities()), forces)
        h_plain = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
        np.testing.assert_allclose(
            (h_damped - h_plain)[:6], np.r_[0.3 * v[:3], 0.7 * v[3:6]], atol=1e-12
        )
        _close(forest.dynamics(q, v, forest.points(frames)).h, h_damped, "h with damping")
    plant.GetJointByName("float").SetDampingVector(context, [0.3, 0.3, 0.1, 0.7, 0.7, 0.7])
    with pytest.raises(UnsupportedForestError, match="one angular and one translational"):
        KinematicForest.from_plant(plant, context, include_damping=True)


def test_other_plants_and_inputs_refused():
    """AutoDiff/unfinalized plants, disabled gravity and wrong state sizes raise."""
    model = models.load("planar3")
    with pytest.raises(UnsupportedForestError, match="float"):
        KinematicForest.from_plant(model.plant.ToAutoDiffXd())
    unfinalized = MultibodyPlant(0.0)
    with pytest.raises(UnsupportedForestError, match="finalized"):
        KinematicForest.from_plant(unfinalized)
    no_gravity = MultibodyPlant(0.0)
    instance = no_gravity.AddModelInstance("floater")
    no_gravity.AddRigidBody("A", instance, _inertia(1.0, np.random.default_rng(4)))
    no_gravity.gravity_field().set_enabled(instance, False)
    no_gravity.Finalize()
    with pytest.raises(UnsupportedForestError, match="gravity"):
        KinematicForest.from_plant(no_gravity)
    forest = KinematicForest.from_plant(model.plant)
    points = forest.points([model.frame("tip")])
    with pytest.raises(ValueError, match="shape"):
        forest.dynamics(np.zeros(2), np.zeros(3), points)


def test_body_index_and_static_points():
    """body_index: welded fingertip → its link's node, table → 0; free/foreign bodies raise."""
    model = models.load("lwr_hand")
    plant = model.plant
    forest = KinematicForest.from_plant(plant)
    arm = model.instances["arm0"]
    tip = plant.GetBodyByName("fingertip", arm)
    assert forest.body_index(tip) == forest.body_index(plant.GetBodyByName("link7", arm)) > 0
    assert forest.body_index(plant.GetBodyByName("table")) == 0
    assert forest.body_index(plant.world_body()) == 0
    with pytest.raises(UnsupportedForestError, match="free body"):
        forest.body_index(plant.GetBodyByName("object"))
    with pytest.raises(UnsupportedForestError, match="free body"):
        forest.point(model.frame("object"), np.zeros(3))
    other = models.load("lwr_hand")  # a body of another plant
    with pytest.raises(UnsupportedForestError, match="another plant"):
        forest.point(other.frame("arm0.fingertip"))


def test_points_kernel_matches_drake_velocities():
    """forest_points_kernel: p_WP, R_WF and v_WP = Drake's J_WP v and shifted body velocity."""
    model = models.load("lwr_hand", fingertip="plate")
    plant = model.plant
    forest = KinematicForest.from_plant(plant)
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(13)
    frames = [model.frame(f"arm{i}.fingertip") for i in range(4)] + [model.frame("arm3.ee")]
    for _ in range(10):
        offsets = [FINGERTIP_POINT] * 4 + [rng.uniform(-0.1, 0.1, 3)]
        q, v = _random_state(forest, model.default_q, rng)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        p_WP, v_WP, R_WF = forest.kinematics(q, v, forest.points(frames, offsets))
        _check_points_vs_drake(plant, context, frames, offsets, v, p_WP, v_WP, R_WF)


def test_bench_forest_reports_both_models():
    """`primo bench forest` runs (a few calls): both models, speed-up = Drake time / kernel time.

    (Timings themselves are never asserted: only that the reported numbers are consistent.)
    """
    from primo.analysis.bench.forest import bench_forest

    result = bench_forest(repeats=50)
    for name in ("lwr_hand", "anymal"):
        row = result[name]
        assert row["points"] == 4 and row["forest_kernel_median_us"] > 0
        assert row["speedup"] == pytest.approx(
            row["drake_calls_median_us"] / row["forest_kernel_median_us"], rel=1e-12
        )


def _fixed_base_plants(rng):
    """(name, plant) of the fixed-base models with static bodies and the tiny prismatic chain."""
    for name in ("planar3", "coman_upper", "lwr"):
        yield name, models.load(name).plant
    yield "tiny", _tiny_plant(rng)[0]


def test_gravity_jacobian_matches_autodiff_of_drake_gravity():
    """∂g/∂q of the forest = the AutoDiffXd Jacobian of Drake's −τ_g, gravity off the z axis.

    Revolute chains and the tiny prismatic-revolute-weld chain (both branches of the kernel);
    symmetric (a Hessian). Tolerance as the module's (1e-10 relative).
    """
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

    rng = np.random.default_rng(21)
    for name, plant in _fixed_base_plants(rng):
        gravity = plant.gravity_field().gravity_vector().copy()
        try:
            plant.mutable_gravity_field().set_gravity_vector([1.5, -2.0, -9.0])
            forest = KinematicForest.from_plant(plant)
            ad = plant.ToAutoDiffXd()
            ad_context = ad.CreateDefaultContext()
            for _ in range(3):
                q = rng.uniform(-1.0, 1.0, plant.num_positions())
                ad.SetPositions(ad_context, InitializeAutoDiff(q).reshape(-1))
                expected = ExtractGradient(-ad.CalcGravityGeneralizedForces(ad_context))
                H = forest.gravity_jacobian(q)
                _close(H, expected, f"{name}: dg/dq")
                _close(H, H.T, f"{name}: dg/dq symmetric")
        finally:
            plant.mutable_gravity_field().set_gravity_vector(gravity)


def test_centroidal_momentum_matches_drake():
    """A_G v = Drake's spatial momentum about the CoM, rows 3..5 = m J_com, p_WC = Drake's CoM.

    Static (world-welded) bodies count in the CoM as in Drake (node 0 keeps their mass).
    """
    rng = np.random.default_rng(22)
    W = JacobianWrtVariable.kV
    for name, plant in _fixed_base_plants(rng):
        forest = KinematicForest.from_plant(plant)
        context = plant.CreateDefaultContext()
        for _ in range(3):
            q = rng.uniform(-1.0, 1.0, plant.num_positions())
            v = rng.normal(size=plant.num_velocities())
            plant.SetPositions(context, q)
            plant.SetVelocities(context, v)
            A, p_WC = forest.centroidal_momentum(q)
            expected_p = plant.CalcCenterOfMassPositionInWorld(context)
            momentum = plant.CalcSpatialMomentumInWorldAboutPoint(context, expected_p)
            J_com = plant.CalcJacobianCenterOfMassTranslationalVelocity(
                context, W, plant.world_frame(), plant.world_frame()
            )
            mass = plant.CalcTotalMass(context)
            _close(p_WC, expected_p, f"{name}: p_WC")
            _close(A @ v, np.r_[momentum.rotational(), momentum.translational()], f"{name}: A v")
            _close(A[3:], mass * J_com, f"{name}: m J_com")


def test_gravity_jacobian_and_centroidal_refuse_floating_bases():
    """The fixed-base terms refuse a floating base by name (their kernels skip its rows)."""
    forest = KinematicForest.from_plant(models.load("anymal").plant)
    q = models.load("anymal").default_q
    with pytest.raises(UnsupportedForestError, match="floating base"):
        forest.gravity_jacobian(q)
    with pytest.raises(UnsupportedForestError, match="floating base"):
        forest.centroidal_momentum(q)
