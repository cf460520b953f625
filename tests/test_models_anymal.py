"""Tests of the ANYmal B model (``models/anymal.py``).

Dimensions, masses, kinematics, inertia
repair, warning-free loading, standing contact at the default pose and a PD-held stance.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from primo import models
from primo.models import anymal
from primo.systems.core.errors import ConfigError

LEGS = ("LF", "RF", "LH", "RH")
SCENES = [
    {"scene": "flat"},
    {"scene": "ramp", "ramp_split": "lateral"},
    {"scene": "ramp", "ramp_split": "longitudinal"},
]
GRAVITY = 9.81  # [m/s²] Drake's default


def _urdf_root() -> ET.Element:
    return ET.parse(anymal.urdf_path()).getroot()


def _foot_surface_distances(model, diagram_context) -> dict[str, float]:
    """Signed distance [m] of each foot sphere to the scene geometry under it (Drake query)."""
    plant = model.plant
    query = plant.get_geometry_query_input_port().Eval(plant.GetMyContextFromRoot(diagram_context))
    inspector = query.inspector()
    ids = {inspector.GetName(i): i for i in inspector.GetAllGeometryIds(Role.kProximity)}
    scene_ids = [i for name, i in ids.items() if name.startswith(("ground::", "ramp::"))]
    distance = query.ComputeSignedDistancePairClosestPoints
    return {
        leg: min(distance(ids[f"anymal::{leg}_FOOT_sphere"], s).distance for s in scene_ids)
        for leg in LEGS
    }


def test_dimensions_and_actuation_order():
    """ANYmal has nq=19, nv=18, nu=12, a quaternion-first floating base and B = [0; I]."""
    model = models.load("anymal")
    plant = model.plant
    assert (plant.num_positions(), plant.num_velocities(), plant.num_actuators()) == (19, 18, 12)
    names = plant.GetPositionNames(model.instances["anymal"], add_model_instance_prefix=False)
    assert names[:7] == ["base_qw", "base_qx", "base_qy", "base_qz", "base_x", "base_y", "base_z"]
    assert names[7:] == [f"{j}_q" for j in anymal.JOINT_NAMES]
    B = plant.MakeActuationMatrix()
    np.testing.assert_array_equal(B, np.vstack([np.zeros((6, 12)), np.eye(12)]))


def test_total_mass_matches_urdf_and_published():
    """The plant's robot mass equals the URDF's mass sum (1e-9 kg) and ANYmal B's ~30 kg (±1.5)."""
    urdf_mass = sum(float(m.get("value")) for m in _urdf_root().iter("mass"))
    model = models.load("anymal")
    plant = model.plant
    mass = plant.CalcTotalMass(plant.CreateDefaultContext(), [model.instances["anymal"]])
    assert mass == pytest.approx(urdf_mass, abs=1e-9)
    # Hutter et al., "ANYmal - a highly mobile and dynamic quadrupedal robot", IROS 2016: 30 kg.
    assert mass == pytest.approx(30.0, abs=1.5)


def test_joint_origins_match_urdf():
    """At q = 0 each revolute joint's child is at its URDF <origin xyz> in the parent (1e-12 m)."""
    model = models.load("anymal")
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.r_[1.0, np.zeros(18)])
    instance = model.instances["anymal"]
    for joint in _urdf_root().iter("joint"):
        if joint.get("type") != "revolute":
            continue
        xyz = np.array([float(v) for v in joint.find("origin").get("xyz").split()])
        parent = plant.GetBodyByName(joint.find("parent").get("link"), instance).body_frame()
        child = plant.GetBodyByName(joint.find("child").get("link"), instance).body_frame()
        np.testing.assert_allclose(child.CalcPose(context, parent).translation(), xyz, atol=1e-12)


def test_foot_position_at_zero_configuration():
    """At q = 0 the LF foot sphere centre is at the hand-summed URDF offsets (1e-12 m)."""
    model = models.load("anymal")
    plant = model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.r_[1.0, np.zeros(18)])
    # base→HAA (0.277, 0.116, 0) + HAA→HFE (0.0635, 0.041, 0) + HFE→KFE (0, 0.109, −0.25)
    # + shank→adapter (0.1, −0.02, 0) + adapter→foot (0, 0, −0.32125) + sphere (0, 0, 0.02325)
    expected = np.array(
        [0.277 + 0.0635 + 0.1, 0.116 + 0.041 + 0.109 - 0.02, -0.25 - 0.32125 + 0.02325]
    )
    p_BF = model.frame("LF_FOOT").CalcPose(context, model.frame("base")).translation()
    np.testing.assert_allclose(p_BF, expected, atol=1e-12)
    # Thigh length (HFE→KFE, 0.25 m vertical) and shank length (KFE→foot frame).
    thigh = plant.GetBodyByName("LF_THIGH").body_frame()
    shank = plant.GetBodyByName("LF_SHANK").body_frame()
    foot = plant.GetBodyByName("LF_FOOT").body_frame()
    assert shank.CalcPose(context, thigh).translation()[2] == pytest.approx(-0.25, abs=1e-12)
    np.testing.assert_allclose(
        foot.CalcPose(context, shank).translation(), [0.1, -0.02, -0.32125], atol=1e-12
    )


def test_limits_from_urdf():
    """Joint position (±9.42 rad), velocity (15 rad/s), effort (80 N·m) limits are the URDF's."""
    plant = models.load("anymal").plant
    root = _urdf_root()
    revolute = [j for j in root.iter("joint") if j.get("type") == "revolute"]
    limits = {j.get("name"): j.find("limit") for j in revolute}
    lower = np.array([float(limits[j].get("lower")) for j in anymal.JOINT_NAMES])
    upper = np.array([float(limits[j].get("upper")) for j in anymal.JOINT_NAMES])
    velocity = np.array([float(limits[j].get("velocity")) for j in anymal.JOINT_NAMES])
    effort = np.array([float(limits[j].get("effort")) for j in anymal.JOINT_NAMES])
    np.testing.assert_array_equal(plant.GetPositionLowerLimits()[7:], lower)
    np.testing.assert_array_equal(plant.GetPositionUpperLimits()[7:], upper)
    np.testing.assert_array_equal(plant.GetVelocityUpperLimits()[6:], velocity)
    np.testing.assert_array_equal(plant.GetEffortUpperLimits(), effort)
    assert effort[0] == 80.0 and velocity[0] == 15.0 and upper[0] == 9.42


def test_only_base_inertia_repaired_to_closed_form():
    """Only link 'base' is repaired, to 1e-6·(I + 11ᵀ/3) kg·m² (rel. 1e-5); all bodies are valid."""
    repaired = anymal.repaired_inertias()
    assert sorted(repaired) == ["base"]
    old, new = repaired["base"]
    np.testing.assert_array_equal(old, np.full((3, 3), 1e-6))
    np.testing.assert_allclose(new, 1e-6 * (np.eye(3) + np.ones((3, 3)) / 3), rtol=1e-5)
    plant = models.load("anymal").plant
    for i in range(1, plant.num_bodies()):
        body = plant.get_body(BodyIndex(i))
        assert body.default_rotational_inertia().CouldBePhysicallyValid(), body.name()
    base = plant.GetBodyByName("base")
    assert base.default_mass() == 1e-6
    np.testing.assert_array_equal(base.default_com(), np.zeros(3))


def test_closest_valid_inertia_properties():
    """closest_valid_inertia keeps valid inertias (1e-15) and fixes seeded random invalid ones."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        a, b = rng.uniform(0.1, 1.0, size=2)
        valid = R @ np.diag([a, b, rng.uniform(abs(a - b), a + b)]) @ R.T
        kept = anymal.closest_valid_inertia(valid, margin=0.0)
        np.testing.assert_allclose(kept, valid, atol=1e-15)
        invalid = R @ np.diag([rng.uniform(-0.1, 0.1), a, a + b + rng.uniform(0.1, 1.0)]) @ R.T
        assert not anymal.is_valid_inertia(invalid)
        fixed = anymal.closest_valid_inertia(invalid)
        assert anymal.is_valid_inertia(fixed, rel_tol=0.0)
        np.testing.assert_allclose(fixed, fixed.T, atol=1e-15)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"simulation": True},
        {"simulation": True, "scene": "ramp"},
        {"simulation": True, "scene": "ramp", "ramp_split": "longitudinal"},
        {"simulation": True, "visuals": "primitive"},
    ],
)
def test_loading_is_warning_free(kwargs, caplog, capfd):
    """Loading (standalone, simulated, ramps, primitive visuals) emits no warning (log, stderr)."""
    kwargs = dict(kwargs)
    builder = DiagramBuilder() if kwargs.pop("simulation", False) else None
    with caplog.at_level(logging.WARNING):
        if builder is None:
            model = models.load("anymal", **kwargs)
        else:
            model = models.load("anymal", builder=builder, time_step=1e-3, **kwargs)
            builder.Build()
    assert model.plant.num_actuators() == 12
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []
    captured = capfd.readouterr()
    assert "warning" not in captured.err.lower() and "warning" not in captured.out.lower()


@pytest.mark.parametrize("options", SCENES, ids=lambda o: "-".join(o.values()))
def test_default_pose_feet_touch_surfaces(options):
    """At default_q every foot sphere's signed distance to its contact surface is within 1 mm."""
    builder = DiagramBuilder()
    model = models.load("anymal", builder=builder, time_step=1e-3, **options)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = model.plant.GetMyContextFromRoot(context)
    np.testing.assert_array_equal(model.plant.GetPositions(plant_context), model.default_q)
    np.testing.assert_array_equal(model.default_q[:4], [1, 0, 0, 0])  # upright, quaternion first
    distances = _foot_surface_distances(model, context)
    assert all(abs(d) < 1e-3 for d in distances.values()), distances
    # Independent check from the surface frames: n·(p_WF − p_WS) − r for the feet on each surface.
    for surface, (_, _, legs) in anymal.contact_surfaces(**options).items():
        X_WS = model.frame(surface).CalcPoseInWorld(plant_context)
        n_W = X_WS.rotation().matrix()[:, 2]
        # 1e-9: models/sdf.py writes poses with 10 significant digits.
        expected_nz = 1.0 if options["scene"] == "flat" else np.cos(np.pi / 4)
        assert n_W[2] == pytest.approx(expected_nz, abs=1e-9)
        for leg in legs:
            p_WF = model.frame(f"{leg}_FOOT").CalcPoseInWorld(plant_context).translation()
            gap = n_W @ (p_WF - X_WS.translation()) - anymal.FOOT_SPHERE_RADIUS
            assert abs(gap) < 1e-3, (surface, leg, gap)


@pytest.mark.parametrize("options", SCENES, ids=lambda o: "-".join(o.values()))
def test_pd_joint_control_keeps_robot_standing(options):
    """Under a fixed joint PD it stands 1 s: base drop < 5 cm, feet carry its weight (5 %)."""
    builder = DiagramBuilder()
    model = models.load("anymal", builder=builder, time_step=1e-3, **options)
    plant = model.plant
    nq, nv, nu = plant.num_positions(), plant.num_velocities(), plant.num_actuators()
    state_projection = np.zeros((2 * nu, nq + nv))  # x = [q, v] → [q_joints, v_joints]
    state_projection[:nu, 7:nq] = np.eye(nu)
    state_projection[nu:, nq + 6 :] = np.eye(nu)
    output_projection = plant.MakeActuationMatrix()[6:, :].T  # joint torques → actuators
    kp, kd = 300.0, 5.0  # [N·m/rad], [N·m·s/rad]
    gains = (kp * np.ones(nu), np.zeros(nu), kd * np.ones(nu))
    pid = builder.AddSystem(PidController(state_projection, output_projection, *gains))
    desired = builder.AddSystem(ConstantVectorSource(np.r_[model.default_q[7:], np.zeros(nu)]))
    builder.Connect(plant.get_state_output_port(), pid.get_input_port_estimated_state())
    builder.Connect(desired.get_output_port(), pid.get_input_port_desired_state())
    builder.Connect(pid.get_output_port_control(), plant.get_actuation_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant_context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    base = plant.GetBodyByName("base", model.instances["anymal"])
    p_WB0 = plant.EvalBodyPoseInWorld(plant_context, base).translation().copy()
    simulator.AdvanceTo(1.0)
    p_WB = plant.EvalBodyPoseInWorld(plant_context, base).translation()
    assert p_WB0[2] - p_WB[2] < 0.05
    assert np.linalg.norm(p_WB[:2] - p_WB0[:2]) < 0.01
    # Net contact force on the robot ≈ its weight: the four foot spheres carry it.
    results = plant.get_contact_results_output_port().Eval(plant_context)
    robot = set(plant.GetBodyIndices(model.instances["anymal"]))
    total = np.zeros(3)
    bodies_in_contact = set()
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        sign = 1.0 if info.bodyB_index() in robot else -1.0
        total += sign * info.contact_force()
        robot_body = info.bodyB_index() if sign > 0 else info.bodyA_index()
        bodies_in_contact.add(plant.get_body(robot_body).name())
    assert bodies_in_contact == {f"{leg}_FOOT" for leg in LEGS}
    weight = plant.CalcTotalMass(plant_context, [model.instances["anymal"]]) * GRAVITY
    np.testing.assert_allclose(total, [0.0, 0.0, weight], atol=0.05 * weight)


@pytest.mark.parametrize(
    "options",
    [{"scene": "moon"}, {"scene": "ramp", "ramp_split": "diagonal"}, {"visuals": "x"}, {"mu": 0.0}],
)
def test_bad_options_raise_config_error(options):
    """Unknown scene/ramp_split/visuals or a non-positive mu raise ConfigError naming the value."""
    with pytest.raises(ConfigError, match=str(list(options.values())[-1])):
        models.load("anymal", **options)


def test_package_found_without_copy():
    """The URDF is read from the installed example-robot-data package (package.xml at the root)."""
    import site
    from pathlib import Path

    root = anymal.package_path()
    assert (root / "package.xml").is_file() and anymal.urdf_path().is_file()
    # inside an installed-packages folder (site-packages, or Debian's dist-packages), not a copy
    installed = [Path(p).resolve() for p in site.getsitepackages() + [site.getusersitepackages()]]
    assert any(folder in root.resolve().parents for folder in installed), root
