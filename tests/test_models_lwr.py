"""Tests of the LWR models (``models/lwr.py``, ``models/lwr11.py``, ``models/lwr_hand.py``).

Dimensions, masses, key lengths, limits, physically valid inertias, warning-free loading,
forward kinematics against the DH table, and the hand's default grasp contacts.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.multibody.tree import BodyIndex, JointActuatorIndex
from pydrake.systems.framework import DiagramBuilder

from primo import models
from primo.models import lwr, lwr11, lwr_hand
from primo.systems.core.errors import ConfigError, ModelError, UnknownNameError

# Published numbers re-typed here (independent of the module's transcription).
PUBLISHED_LINK_MASSES = (2.6994, 2.7000, 2.5608, 2.6948, 2.8900, 0.3300, 0.4250)  # [kg]
PUBLISHED_BASE_MASS = 2.0  # [kg]
PUBLISHED_LIMITS_DEG = (170, 120, 170, 120, 170, 120, 170)
PUBLISHED_EFFORTS = (176, 176, 100, 100, 100, 38, 38)  # [N·m]
CASES = [
    ("lwr", {}),
    ("lwr11", {}),
    ("lwr_hand", {"obj": "box"}),
    ("lwr_hand", {"obj": "cylinder"}),
]
CASE_IDS = ["lwr", "lwr11", "hand-box", "hand-cylinder"]


def _world_position(model, frame: str, q=None) -> np.ndarray:
    plant = model.plant
    context = plant.CreateDefaultContext()
    if q is not None:
        plant.SetPositions(context, q)
    return model.frame(frame).CalcPoseInWorld(context).translation()


def _hand_diagram(obj: str):
    builder = DiagramBuilder()
    model = models.load("lwr_hand", builder=builder, time_step=1e-3, obj=obj)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = model.plant.GetMyContextFromRoot(context)
    query = model.plant.get_geometry_query_input_port().Eval(plant_context)
    return model, query


def test_unknown_model_name_lists_valid_names():
    """primo.models.load('nope') raises UnknownNameError naming lwr, lwr11 and lwr_hand as valid."""
    with pytest.raises(UnknownNameError) as info:
        models.load("nope")
    assert {"lwr", "lwr11", "lwr_hand"} <= set(info.value.valid)
    assert "lwr_hand" in str(info.value)


@pytest.mark.parametrize(
    "name, options, dims",
    [
        ("lwr", {}, (7, 7, 7)),
        ("lwr11", {}, (11, 11, 11)),
        ("lwr_hand", {}, (4 * 7 + 7, 4 * 7 + 6, 28)),
    ],
)
def test_dimensions(name, options, dims):
    """nq, nv, nu: lwr 7/7/7, lwr11 11/11/11, lwr_hand 35/34/28 (28 joints + free object)."""
    plant = models.load(name, **options).plant
    assert (plant.num_positions(), plant.num_velocities(), plant.num_actuators()) == dims


def test_lwr_total_mass_is_sum_of_published_masses():
    """The LWR's total mass is the published base + link masses (+ the 1 g tool) within 1 g."""
    model = models.load("lwr")
    mass = model.plant.CalcTotalMass(model.plant.CreateDefaultContext())
    expected = PUBLISHED_BASE_MASS + sum(PUBLISHED_LINK_MASSES) + lwr.TOOL_MASS
    assert mass == pytest.approx(expected, abs=1e-3)
    assert mass == pytest.approx(16.3, abs=0.01)


def test_lwr11_total_mass_adds_two_upper_arm_modules():
    """lwr11 weighs the LWR's mass plus two copies of links 3 and 4 (within 1 g)."""
    model = models.load("lwr11")
    mass = model.plant.CalcTotalMass(model.plant.CreateDefaultContext())
    expected = PUBLISHED_BASE_MASS + sum(PUBLISHED_LINK_MASSES) + 2 * (2.5608 + 2.6948)
    assert mass == pytest.approx(expected, abs=1e-3)


@pytest.mark.parametrize("obj, object_mass", [("box", 9.2), ("cylinder", 3.0)])
def test_hand_total_mass(obj, object_mass):
    """The hand (without the table) weighs 4 × (LWR + fingertip sphere) + the thesis object."""
    model = models.load("lwr_hand", obj=obj)
    plant = model.plant
    instances = [model.instances[f"arm{i}"] for i in range(4)] + [model.instances["object"]]
    mass = plant.CalcTotalMass(plant.CreateDefaultContext(), instances)
    tip = 2700.0 * 4 / 3 * math.pi * 0.025**3  # aluminium sphere of radius 25 mm
    expected = 4 * (PUBLISHED_BASE_MASS + sum(PUBLISHED_LINK_MASSES) + tip) + object_mass
    assert mass == pytest.approx(expected, abs=4e-3)


def test_lwr_key_lengths_at_zero():
    """At q = 0 the LWR's ee is at 0.31+0.4+0.39+0.078 = 1.178 m, elbow 0.71 m, shoulder 0.31 m."""
    model = models.load("lwr")
    q0 = np.zeros(7)
    np.testing.assert_allclose(_world_position(model, "ee", q0), [0, 0, 1.178], atol=1e-9)
    np.testing.assert_allclose(_world_position(model, "elbow", q0), [0, 0, 0.71], atol=1e-9)
    np.testing.assert_allclose(_world_position(model, "shoulder", q0), [0, 0, 0.31], atol=1e-9)


def test_lwr11_key_lengths_and_axes():
    """lwr11 at q = 0: ee 1.978 m, elbow (j8) 1.51 m, shoulder (j4) 0.71 m; axes alternate."""
    model = models.load("lwr11")
    q0 = np.zeros(11)
    ee_height = 0.31 + 3 * 0.4 + 0.39 + 0.078
    np.testing.assert_allclose(_world_position(model, "ee", q0), [0, 0, ee_height], atol=1e-9)
    np.testing.assert_allclose(_world_position(model, "elbow", q0), [0, 0, 1.51], atol=1e-9)
    np.testing.assert_allclose(_world_position(model, "shoulder", q0), [0, 0, 0.71], atol=1e-9)
    plant, instance = model.plant, model.instances["lwr11"]
    axes = [plant.GetJointByName(f"link{i}_joint", instance).revolute_axis() for i in range(1, 12)]
    for i, axis in enumerate(axes):
        expected_roll = i % 2 == 0
        assert abs(axis[2]) == pytest.approx(1.0 if expected_roll else 0.0)
        assert abs(axis[1]) == pytest.approx(0.0 if expected_roll else 1.0)


@pytest.mark.parametrize("name, options", CASES, ids=CASE_IDS)
def test_limits_present_on_every_actuated_joint(name, options):
    """Every actuated joint has published position/effort limits (lwr11: ≥) and a velocity limit."""
    plant = models.load(name, **options).plant
    assert plant.num_actuators() > 0
    for k in range(plant.num_actuators()):
        actuator = plant.get_joint_actuator(JointActuatorIndex(k))
        joint = actuator.joint()
        index = int(joint.name().removeprefix("link").removesuffix("_joint")) - 1
        module = lwr11.LWR11_MODULES[index] if name == "lwr11" else index
        limit = math.radians(PUBLISHED_LIMITS_DEG[module])
        assert joint.position_upper_limits()[0] == pytest.approx(limit)
        assert joint.position_lower_limits()[0] == pytest.approx(-limit)
        assert 0 < joint.velocity_upper_limits()[0] < 10  # [rad/s]
        if name != "lwr11":
            assert actuator.effort_limit() == pytest.approx(PUBLISHED_EFFORTS[module])
        else:
            assert actuator.effort_limit() >= PUBLISHED_EFFORTS[module]


def _upright_moments(model) -> np.ndarray:
    """Σ m_i (z_com_i − z_k) [kg·m] above each joint k at q = 0, from the plant's own bodies."""
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.zeros(plant.num_positions()))
    count = plant.num_actuators()
    actuators = [plant.get_joint_actuator(JointActuatorIndex(k)) for k in range(count)]
    joints = [actuator.joint() for actuator in actuators]
    moments = []
    for k, joint in enumerate(joints):
        z_k = joint.frame_on_child().CalcPoseInWorld(context).translation()[2]
        total = 0.0
        for later in joints[k:]:
            body = later.child_body()
            p_com = body.EvalPoseInWorld(context) @ body.CalcCenterOfMassInBodyFrame(context)
            total += body.get_mass(context) * (p_com[2] - z_k)
        moments.append(total)
    return np.array(moments)


def test_lwr11_efforts_keep_the_lwr_gravity_margin():
    """lwr11 effort = LWR module effort × max(1, moment above the joint / LWR's), Drake's bodies."""
    lwr_moments = _upright_moments(models.load("lwr"))
    model = models.load("lwr11")
    moments = _upright_moments(model)
    plant = model.plant
    for k in range(plant.num_actuators()):
        module = lwr11.LWR11_MODULES[k]
        expected = PUBLISHED_EFFORTS[module] * max(1.0, moments[k] / lwr_moments[module])
        effort = plant.get_joint_actuator(JointActuatorIndex(k)).effort_limit()
        assert effort == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("name, options", CASES, ids=CASE_IDS)
def test_inertias_physically_valid(name, options):
    """Every body's inertia is physically valid, with the triangle inequality about its CoM."""
    plant = models.load(name, **options).plant
    for k in range(1, plant.num_bodies()):
        body = plant.get_body(BodyIndex(k))
        M = body.default_spatial_inertia()
        assert M.IsPhysicallyValid(), body.name()
        I_Bcm = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        moments = np.linalg.eigvalsh(I_Bcm)
        assert moments.min() > 0, body.name()
        for i in range(3):
            assert moments[i] <= moments[(i + 1) % 3] + moments[(i + 2) % 3] + 1e-12, body.name()


@pytest.mark.parametrize("name, options", CASES, ids=CASE_IDS)
@pytest.mark.parametrize("with_builder", [False, True], ids=["standalone", "builder"])
def test_loading_produces_no_warnings(name, options, with_builder, caplog, capfd):
    """Loading (standalone, or into a DiagramBuilder at time_step 1e-3) logs/prints no warning."""
    capfd.readouterr()
    with caplog.at_level(logging.WARNING):
        if with_builder:
            models.load(name, builder=DiagramBuilder(), time_step=1e-3, **options)
        else:
            models.load(name, **options)
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []
    captured = capfd.readouterr()
    assert captured.err == ""
    assert "warn" not in captured.out.lower()


def test_lwr_forward_kinematics_matches_dh_table(rng):
    """The ee pose equals the standard-DH forward kinematics at seeded random q (1e-9)."""
    model = models.load("lwr")
    plant = model.plant
    context = plant.CreateDefaultContext()
    limits = np.radians(PUBLISHED_LIMITS_DEG)
    for _ in range(5):
        q = rng.uniform(-limits, limits)
        plant.SetPositions(context, q)
        X = model.frame("ee").CalcPoseInWorld(context).GetAsMatrix4()
        np.testing.assert_allclose(X, _independent_dh(q), atol=1e-9)


def _independent_dh(q) -> np.ndarray:
    # Standard DH, written out from the published table: d, a = 0, alpha.
    d = (0.31, 0, 0.4, 0, 0.39, 0, 0.078)
    alpha = (math.pi / 2, -math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, 0)
    T = np.eye(4)
    for qi, di, ai in zip(q, d, alpha):
        c, s = math.cos(qi), math.sin(qi)
        Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
        Tz = np.eye(4)
        Tz[2, 3] = di
        ca, sa = math.cos(ai), math.sin(ai)
        Rx = np.array([[1, 0, 0, 0], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1]])
        T = T @ Rz @ Tz @ Rx
    return T


def test_module_dh_helper_agrees_with_independent_dh(rng):
    """primo.models.lwr.dh_forward_kinematics equals the test's own DH product (1e-12)."""
    for _ in range(3):
        q = rng.uniform(-2, 2, 7)
        np.testing.assert_allclose(lwr.dh_forward_kinematics(q), _independent_dh(q), atol=1e-12)


@pytest.mark.parametrize("obj", ["box", "cylinder"])
def test_hand_default_fingertips_touch_object(obj):
    """At default_q every fingertip↔object signed distance is in [−2 mm, +1 mm]."""
    model, query = _hand_diagram(obj)
    inspector = query.inspector()
    ids = {inspector.GetName(g): g for g in inspector.GetAllGeometryIds(Role.kProximity)}
    for i in range(4):
        pair = query.ComputeSignedDistancePairClosestPoints(
            ids[f"arm{i}::fingertip_collision"], ids["object::object_collision"]
        )
        assert -2e-3 <= pair.distance <= 1e-3, (i, pair.distance)


@pytest.mark.parametrize("obj", ["box", "cylinder"])
def test_hand_default_object_clear_of_table_and_only_fingertips_touch(obj):
    """At default_q the object is ≥ 0.1 m above the table; only fingertip–object pairs touch."""
    model, query = _hand_diagram(obj)
    inspector = query.inspector()
    ids = {inspector.GetName(g): g for g in inspector.GetAllGeometryIds(Role.kProximity)}
    table_gap = query.ComputeSignedDistancePairClosestPoints(
        ids["object::object_collision"], ids["table::top"]
    )
    assert table_gap.distance >= 0.1
    touching = {
        tuple(sorted((inspector.GetName(p.id_A), inspector.GetName(p.id_B))))
        for p in query.ComputeSignedDistancePairwiseClosestPoints(0.0)
    }
    assert touching == {
        tuple(sorted((f"arm{i}::fingertip_collision", "object::object_collision")))
        for i in range(4)
    }


def test_hand_frames_and_object_pose():
    """The hand has arm{i}.fingertip/ee and object frames; the object starts at default height."""
    model = models.load("lwr_hand")
    for i in range(4):
        model.frame(f"arm{i}.fingertip")
        model.frame(f"arm{i}.ee")
    p_object = _world_position(model, "object")
    np.testing.assert_allclose(p_object, [0, 0, lwr_hand.object_default_height()], atol=1e-12)
    with pytest.raises(UnknownNameError):
        model.frame("arm4.ee")


def test_hand_unknown_object_raises():
    """lwr_hand with obj='sphere' raises ConfigError naming the valid objects."""
    with pytest.raises(ConfigError, match="cylinder"):
        models.load("lwr_hand", obj="sphere")


def test_octagonal_prism_inertia_matches_integration():
    """The octagonal prism's closed-form inertia equals a triangle-fan integration (1e-12 rel.)."""
    side, height, mass = 0.2, 0.3, 9.2
    ring = lwr_hand.octagonal_prism_vertices(side, height)[:8, :2]
    # Second moments of the polygon about its centroid (origin) from its triangle fan.
    area = Ixx_a = Iyy_a = 0.0
    for k in range(8):
        (x1, y1), (x2, y2) = ring[k], ring[(k + 1) % 8]
        cross = x1 * y2 - x2 * y1
        area += cross / 2
        Ixx_a += cross * (y1 * y1 + y1 * y2 + y2 * y2) / 12  # ∫ y² dA
        Iyy_a += cross * (x1 * x1 + x1 * x2 + x2 * x2) / 12  # ∫ x² dA
    assert area == pytest.approx(2 * (1 + math.sqrt(2)) * side**2, rel=1e-12)
    izz = mass * (Ixx_a + Iyy_a) / area
    ixx = mass * Ixx_a / area + mass * height**2 / 12
    np.testing.assert_allclose(
        lwr_hand.octagonal_prism_inertia(mass, side, height), (ixx, ixx, izz), rtol=1e-12
    )
    # The shipped mesh is the one the module generates (apothem = face distance).
    assert lwr_hand.OCTAGON_OBJ.read_text() == lwr_hand.octagonal_prism_obj_text()
    assert ring[:, 0].max() == pytest.approx(lwr_hand.octagon_apothem(side), rel=1e-12)


def test_hand_reach_posture_out_of_reach_raises():
    """reach_posture raises ModelError for a point beyond the LWR's 0.79 m upper+fore-arm reach."""
    with pytest.raises(ModelError):
        lwr_hand.reach_posture(1.2, 0.3, 0.025)


def _plate_diagram(obj: str):
    builder = DiagramBuilder()
    model = models.load("lwr_hand", builder=builder, time_step=1e-3, obj=obj, fingertip="plate")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    query = model.scene_graph.get_query_output_port().Eval(
        model.scene_graph.GetMyContextFromRoot(context)
    )
    return model, query


def test_hand_plate_feet_geometry_and_contact_plane():
    """Plate fingertip: three feet on a circle of 25 mm, apex up, tips in the controlled plane.

    Checked in world at default_q against the fingertip frame and the object (1e-9 m): every
    foot centre is foot_radius behind the plane through the controlled contact point normal to
    the flange axis, the three are 120° apart, and foot 0 is straight above the plate centre.
    """
    model, query = _plate_diagram("box")
    plate = lwr_hand.PLATE
    inspector = query.inspector()
    context = model.plant.CreateDefaultContext()
    for i in range(4):
        X_WF = model.frame(f"arm{i}.fingertip").CalcPoseInWorld(context)
        p_WP = X_WF.multiply(np.asarray(lwr_hand.FINGERTIP_CONTACT_OFFSET))  # controlled point
        n_W = X_WF.rotation().col(2)  # flange axis, towards the object
        centers = []
        for k in range(3):
            (gid,) = [
                g
                for g in inspector.GetAllGeometryIds(Role.kProximity)
                if inspector.GetName(g) == f"arm{i}::fingertip_foot{k}"
            ]
            centers.append(query.GetPoseInWorld(gid).translation())
        centers = np.array(centers)
        np.testing.assert_allclose((centers - p_WP) @ n_W, -plate.foot_radius, atol=1e-9)
        radial = centers - p_WP - np.outer((centers - p_WP) @ n_W, n_W)
        np.testing.assert_allclose(np.linalg.norm(radial, axis=1), plate.foot_circumradius)
        np.testing.assert_allclose(radial[0] / plate.foot_circumradius, [0, 0, 1], atol=1e-9)
        np.testing.assert_allclose(radial.sum(axis=0), 0, atol=1e-9)


@pytest.mark.parametrize("obj", ["box", "cylinder"])
def test_hand_plate_feet_touch_object(obj):
    """At default_q every foot penetrates the object by SQUEEZE (1e-6 m), also on the cylinder.

    On the cylinder the lower feet are y = ρ√3/2 beside the line of contact; a flange pitch of
    0 would leave them √((R + r − SQUEEZE)² + y²) − R − r ≈ +1 mm off (checked as well).
    """
    model, query = _plate_diagram(obj)
    inspector = query.inspector()
    ids = {inspector.GetName(g): g for g in inspector.GetAllGeometryIds(Role.kProximity)}
    assert "arm0::fingertip_collision" not in ids
    for i in range(4):
        for k in range(3):
            pair = query.ComputeSignedDistancePairClosestPoints(
                ids[f"arm{i}::fingertip_foot{k}"], ids["object::object_collision"]
            )
            assert pair.distance == pytest.approx(-lwr_hand.SQUEEZE, abs=1e-6), (i, k)
    u, dz, pitch = lwr_hand.plate_grasp(lwr_hand.hand_object(obj))
    if obj == "box":
        assert pitch == 0.0 and dz == 0.0
    else:
        R, r = lwr_hand.CYLINDER_RADIUS, lwr_hand.PLATE.foot_radius
        y = lwr_hand.PLATE.foot_circumradius * np.sqrt(3) / 2
        flat_gap = np.hypot(R + r - lwr_hand.SQUEEZE, y) - R - r  # [m] without the pitch
        assert 0.5e-3 < flat_gap < 2e-3 and 0.01 < pitch < 0.1  # [rad]


def test_hand_plate_same_frames_mass_and_posture_as_sphere():
    """Box: the plate keeps the sphere's fingertip frames, default_q and mass matrix (1e-12)."""
    sphere = models.load("lwr_hand")
    plate = models.load("lwr_hand", fingertip="plate")
    np.testing.assert_allclose(plate.default_q, sphere.default_q, atol=1e-12)
    mass_matrices, tip_poses = [], []
    for model in (sphere, plate):
        context = model.plant.CreateDefaultContext()
        mass_matrices.append(model.plant.CalcMassMatrix(context))
        X = [model.frame(f"arm{i}.fingertip").CalcPoseInWorld(context) for i in range(4)]
        tip_poses.append(np.array([x.GetAsMatrix4() for x in X]))
    np.testing.assert_allclose(mass_matrices[1], mass_matrices[0], atol=1e-12)
    np.testing.assert_allclose(tip_poses[1], tip_poses[0], atol=1e-12)
    with pytest.raises(ConfigError, match="plate"):
        models.load("lwr_hand", fingertip="disc")
