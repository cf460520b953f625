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
    JacobianWrtVariable,
    MultibodyForces,
    PrismaticJoint,
    RevoluteJoint,
    SpatialInertia,
    UniversalJoint,
    WeldJoint,
)

import models
from diagrams.contact_scenarios import FINGERTIP_POINT
from systems.errors import ModelError
from systems.kinematic_forest import (
    Q_INDEX,
    KinematicForest,
    UnsupportedForestError,
    forest_dynamics_kernel,
)

RTOL = 1e-10  # relative to max(1, max|Drake|) of each compared quantity
KV = JacobianWrtVariable.kV


def _close(ours, drake, what):
    scale = max(1.0, float(np.max(np.abs(drake))) if np.size(drake) else 1.0)
    error = float(np.max(np.abs(np.asarray(ours) - np.asarray(drake)))) if np.size(drake) else 0
    assert error <= RTOL * scale, f"{what}: max error {error:.3e} (scale {scale:.3g})"


def _random_state(forest, q0, rng, spread=1.0):
    """q: forest joints ± spread around q0, random unit quaternions for free bodies; v ~ N(0,1)."""
    q = np.array(q0, dtype=float)
    q_forest = forest.nodes_i[1:, Q_INDEX]
    q[q_forest] += rng.uniform(-spread, spread, q_forest.size)
    for start in forest.free_position_starts:
        quaternion = rng.normal(size=4)
        q[start : start + 4] = quaternion / np.linalg.norm(quaternion)
        q[start + 4 : start + 7] += rng.normal(scale=0.1, size=3)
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


def test_floating_base_with_children_refused():
    """ANYmal (a floating base with legs attached) raises UnsupportedForestError."""
    with pytest.raises(UnsupportedForestError, match="floating base"):
        KinematicForest.from_plant(models.load("anymal").plant)


def test_free_body_with_welded_attachment_refused():
    """A free body with another body welded to it is not a 'free DoF' body: refused."""
    rng = np.random.default_rng(2)
    plant = MultibodyPlant(0.0)
    base = plant.AddRigidBody("base", _inertia(1.0, rng))
    sensor = plant.AddRigidBody("sensor", _inertia(0.1, rng))
    plant.WeldFrames(base.body_frame(), sensor.body_frame(), _pose(rng))
    plant.Finalize()
    with pytest.raises(UnsupportedForestError, match="'base'.*floating base"):
        KinematicForest.from_plant(plant)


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
    W = plant.world_frame()
    for _ in range(10):
        offsets = [FINGERTIP_POINT] * 4 + [rng.uniform(-0.1, 0.1, 3)]
        q, v = _random_state(forest, model.default_q, rng)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        p_WP, v_WP, R_WF = forest.kinematics(q, v, forest.points(frames, offsets))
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
