"""Four KUKA LWR IV+ on a table as a four-fingered hand around a free object (thesis Sec. 5.4).

Thesis setup (Sec. 5.4.1, Figs. 5.4–5.7): four LWR IV+ mounted on a table form "an enormous hand
with four fingers", treated as one underactuated system with 28 active joints and six virtual
joints for the free-floating object (Eq. 5.10–5.15); each end-effector is a triangular plate with
three rubber feet, with one controlled contact point per arm. Objects (both 0.3 m high): a
cylinder (3.0 kg, radius 0.15 m) and a box with an octagonal base (9.2 kg, side 0.2 m).

Model:

- instances ``arm0``..``arm3`` (:func:`primo.models.lwr.add_lwr_arm`), ``object`` (a free body, 6
  DoF,
  held only by simulated contact), ``table`` (static box, top face at z = 0).
- arm i's base is on the table at radius ``BASE_RADIUS`` from the object's axis, at azimuth
  45° + i·90°, its x axis pointing at the object; the fingertip pushes radially on the
  object's side at mid-height. For the octagonal box the four contacts are on four faces (face
  normals at 45° + i·90°).
- fingertip (option ``fingertip``, :data:`FINGERTIP_KINDS`): ``"sphere"`` — one rubber sphere
  (:class:`primo.models.lwr.Fingertip`, r = 25 mm, center 25 mm beyond the flange), one contact
  point, so the fingertip may roll on the object's face; ``"plate"`` — the thesis' end-effector,
  Sec. 5.4.1: "The end-effectors consist of a triangular metal plate with three small rubber
  feet mounted near each corner. This enables to make stable contact also on non-planar
  surfaces, even though only a single contact point per manipulator is controlled." The plate's
  dimensions are not published; ours (:class:`FingertipPlate`): three collision spheres
  (feet) of radius 6 mm whose centres are the corners of an equilateral triangle of side
  43.3 mm (circumradius 25 mm) in the plate plane, one foot vertically above the plate centre
  at the default posture; the feet's outermost points lie in the plane 25 mm beyond the
  ``fingertip`` frame, i.e. at the sphere's contact point, so the controlled contact point
  (``FINGERTIP_CONTACT_OFFSET`` in the ``fingertip`` frame, the plate centre on the contact
  surface) is the same for both kinds, and so is the default posture on the box; on the
  cylinder the plate's flange is pitched up by 2.3° so that all three feet touch
  (:func:`plate_grasp`; a flat plate's lower feet would be 1 mm off). Mass and inertia are the
  sphere's (the plate's are not published either), so only the contact geometry differs; the
  plate and its stem are visual only (a disc of the triangle's circumradius, 30 mm, and a rod).
- the object rests ``OBJECT_CLEARANCE`` above the table; ``default_q`` (the joints' and the free
  body's default positions) puts every fingertip ``SQUEEZE`` into the object's side, computed
  by closed-form planar inverse kinematics (:func:`reach_posture`), elbow up, flange horizontal
  (plate on the cylinder: pitched, see above).
- frames: ``arm{i}.fingertip`` (sphere center; for the plate the same pose, 25 mm beyond the
  flange), ``arm{i}.ee`` (flange), ``object`` (body frame at the object's CoM).

Octagonal prism inertia (regular octagon of side s, height h, mass m; n = 8): the polar second
moment of area of a regular n-gon per unit area is ``J/A = s² (1 + 3 cot²(π/n)) / 24`` and
``I_x = I_y = J/2``, so ``Izz = m s² (1 + 3 cot²(π/8)) / 24`` and
``Ixx = Iyy = m s² (1 + 3 cot²(π/8)) / 48 + m h² / 12`` (see :func:`octagonal_prism_inertia`).
Its collision/visual geometry is the convex mesh ``models/data/octagonal_prism.obj`` (written by
:func:`write_octagonal_prism_obj`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, Cylinder, GeometrySet, SceneGraph, Sphere
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import SpatialInertia

from primo.models import sdf
from primo.models.lwr import (
    D_BASE_SHOULDER,
    D_ELBOW_WRIST,
    D_SHOULDER_ELBOW,
    D_WRIST_FLANGE,
    LWR_LINKS,
    Fingertip,
    add_lwr_arm,
)
from primo.models.registry import ModelEntry, ModelParts
from primo.systems.core.errors import ConfigError, ModelError

NUM_ARMS = 4
BASE_RADIUS = 0.9  # [m] horizontal distance object axis → arm base (A1 axis)
OBJECT_CLEARANCE = 0.15  # [m] gap object bottom ↔ table top at the default pose
OBJECT_HEIGHT = 0.3  # [m] both thesis objects
SQUEEZE = 0.5e-3  # [m] fingertip penetration at default_q (contacts active at t = 0)
TABLE_SIZE = (1.8, 1.8, 0.05)  # [m]
TABLE_MU = 0.5
OBJECT_MU = 1.0  # with the fingertip's 1.0, Drake's combined μ = 2μ₁μ₂/(μ₁+μ₂) = 1.0
FINGERTIP = Fingertip()
FINGERTIP_KINDS = ("sphere", "plate")
# The controlled contact point in the ``fingertip`` frame (z along the flange axis, towards the
# object): the sphere's surface point facing the object / the plate centre in the feet's plane.
FINGERTIP_CONTACT_OFFSET = (0.0, 0.0, FINGERTIP.radius)  # [m]


@dataclass(frozen=True)
class FingertipPlate:
    """Our dimensions of the thesis' triangular plate with three rubber feet (module docstring).

    Attributes:
        foot_radius: radius of each foot's collision sphere [m].
        foot_circumradius: distance plate centre → foot centre in the plate plane [m] (the feet
            are the corners of an equilateral triangle of side √3 times this).
        plate_circumradius: the (visual) plate's size [m].
        plate_thickness: [m] (visual).
        contact_z: the feet's outermost points (the contact plane) along z of the
            ``fingertip`` frame [m]; the foot centres are ``foot_radius`` below.
    """

    foot_radius: float = 0.006
    foot_circumradius: float = 0.025
    plate_circumradius: float = 0.030
    plate_thickness: float = 0.004
    contact_z: float = FINGERTIP_CONTACT_OFFSET[2]

    def foot_centers(self) -> np.ndarray:
        """The feet's centres (3×3) [m] in the ``fingertip`` frame.

        Azimuths π + k·2π/3 about z: at the default posture the fingertip's −x axis points up
        (world +z), so one foot is above the plate centre and two are below, side by side.
        """
        angles = math.pi + np.arange(3) * 2 * math.pi / 3
        rho, z = self.foot_circumradius, self.contact_z - self.foot_radius
        return np.column_stack([rho * np.cos(angles), rho * np.sin(angles), np.full(3, z)])


PLATE = FingertipPlate()

BOX_MASS = 9.2  # [kg] thesis Sec. 5.4.1
BOX_SIDE = 0.2  # [m] octagon side ("each surface width l = 0.2 m")
CYLINDER_MASS = 3.0  # [kg]
CYLINDER_RADIUS = 0.15  # [m]

DATA_DIR = Path(__file__).resolve().parent / "data"
OCTAGON_OBJ = DATA_DIR / "octagonal_prism.obj"


def octagon_apothem(side: float) -> float:
    """Center→face distance of a regular octagon of side ``side`` [m]: s / (2 tan(π/8))."""
    return side / (2 * math.tan(math.pi / 8))


def octagonal_prism_inertia(mass: float, side: float, height: float) -> tuple[float, float, float]:
    """(ixx, iyy, izz) [kg·m²] of a solid regular octagonal prism about its CoM (axis z).

    ``Izz = m s² (1 + 3 cot²(π/8)) / 24``, ``Ixx = Iyy = Izz / 2 + m h² / 12``.
    """
    cot = 1 / math.tan(math.pi / 8)
    izz = mass * side**2 * (1 + 3 * cot**2) / 24
    ixx = izz / 2 + mass * height**2 / 12
    return ixx, ixx, izz


def octagonal_prism_vertices(side: float, height: float) -> np.ndarray:
    """The 16 vertices (16×3) [m], centered, face normals at multiples of 45° (a face at +x)."""
    R = side / (2 * math.sin(math.pi / 8))  # circumradius
    angles = math.pi / 8 + np.arange(8) * math.pi / 4
    ring = np.column_stack([R * np.cos(angles), R * np.sin(angles)])
    return np.vstack([np.column_stack([ring, np.full(8, z)]) for z in (-height / 2, height / 2)])


def octagonal_prism_obj_text(side: float = BOX_SIDE, height: float = OBJECT_HEIGHT) -> str:
    """Wavefront OBJ text of the prism (outward-facing triangles)."""
    lines = [f"# regular octagonal prism, side {side:.6g} m, height {height:.6g} m (lwr_hand.py)"]
    lines += [f"v {x:.12g} {y:.12g} {z:.12g}" for x, y, z in octagonal_prism_vertices(side, height)]
    faces = []
    for k in range(8):  # sides (bottom ring 1..8, top ring 9..16, 1-based)
        a, b = k + 1, (k + 1) % 8 + 1
        faces += [(a, b, b + 8), (a, b + 8, a + 8)]
    for k in range(1, 7):  # bottom (normal −z) and top (normal +z) fans
        faces += [(1, k + 2, k + 1), (9, k + 9, k + 10)]
    lines += [f"f {a} {b} {c}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def write_octagonal_prism_obj(path: Path = OCTAGON_OBJ) -> None:
    """Writes the shipped mesh file (a development step; the package ships its output)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(octagonal_prism_obj_text())


@dataclass(frozen=True)
class HandObject:
    """A thesis object: mass, inertia, geometry and the center→contact-face distance."""

    mass: float
    inertia: tuple[float, float, float]
    geometry: str
    face_distance: float  # [m] horizontal distance from the axis to the contacted side
    side_radius: float = math.inf  # [m] the side's horizontal radius of curvature (∞: flat)


def hand_object(obj: str) -> HandObject:
    """The thesis object ``obj`` ∈ {"box", "cylinder"} (Sec. 5.4.1)."""
    if obj == "box":
        if not OCTAGON_OBJ.is_file():
            raise ModelError(f"missing package data file {OCTAGON_OBJ}")
        geometry = f"<mesh><uri>{OCTAGON_OBJ.as_uri()}</uri><drake:declare_convex/></mesh>"
        return HandObject(
            BOX_MASS,
            octagonal_prism_inertia(BOX_MASS, BOX_SIDE, OBJECT_HEIGHT),
            geometry,
            octagon_apothem(BOX_SIDE),
        )
    if obj == "cylinder":
        return HandObject(
            CYLINDER_MASS,
            sdf.solid_cylinder_inertia(CYLINDER_MASS, CYLINDER_RADIUS, OBJECT_HEIGHT),
            sdf.cylinder(CYLINDER_RADIUS, OBJECT_HEIGHT),
            CYLINDER_RADIUS,
            CYLINDER_RADIUS,
        )
    raise ConfigError(
        f"lwr_hand: unknown obj {obj!r}; valid: 'box', 'cylinder'", key="obj", value=obj
    )


def reach_posture(x: float, z: float, tip_offset: float, pitch: float = 0.0) -> np.ndarray:
    """LWR joint angles [rad] putting the point ``tip_offset`` beyond the flange at (x, 0, z).

    Closed-form planar IK in the arm's x–z plane (base frame; q1 = q3 = q5 = q7 = 0), elbow up,
    flange pointing along +x tilted up by ``pitch`` [rad]. With the joint axes of
    :mod:`primo.models.lwr` (A2 −y, A4 +y, A6 −y) the link directions, measured from +z towards +x,
    are φ2 = −q2, φ4 = φ2 + q4, φ6 = φ4 − q6 (= π/2 − pitch).

    Raises:
        ModelError: the point is out of reach or needs a joint beyond its limit.
    """
    a, b = D_SHOULDER_ELBOW, D_ELBOW_WRIST
    phi6 = math.pi / 2 - pitch
    reach = D_WRIST_FLANGE + tip_offset
    # wrist (A6) relative to A2
    wx, wz = x - reach * math.sin(phi6), z - D_BASE_SHOULDER - reach * math.cos(phi6)
    dist2 = wx * wx + wz * wz
    cos_q4 = (dist2 - a * a - b * b) / (2 * a * b)
    if abs(cos_q4) >= 1:
        raise ModelError(f"lwr_hand: point ({x:.3f}, {z:.3f}) m is out of the LWR's reach")
    q4 = math.acos(cos_q4)  # > 0: elbow up for a reach towards +x
    phi2 = math.atan2(wx, wz) - math.atan2(b * math.sin(q4), a + b * math.cos(q4))
    phi4 = phi2 + q4
    q = np.array([0.0, -phi2, 0.0, q4, 0.0, phi4 - phi6, 0.0])
    for link, angle in zip(LWR_LINKS, q):
        if abs(angle) > link.limit:
            raise ModelError(f"lwr_hand: {link.name} angle {angle:.3f} rad is beyond its limit")
    return q


def plate_grasp(spec: HandObject, plate: FingertipPlate = PLATE) -> tuple[float, float, float]:
    """(u, dz, pitch): the plate's fingertip-frame pose at the default grasp.

    u [m]: horizontal distance object axis → fingertip frame origin; dz [m]: its height above
    the controlled contact point (which is at the object's mid-height); pitch [rad]: the
    flange axis tilted up (as :func:`reach_posture`). Every foot penetrates the side by
    SQUEEZE: on a flat face (``side_radius`` = ∞) the plate is parallel to it (pitch 0); on a
    cylinder of radius R the upper foot is on the line of contact (centre R + r − SQUEEZE from
    the axis) and the lower two, y = ρ√3/2 beside it, need a centre distance
    √((R + r − SQUEEZE)² − y²) along the normal, so the plate is pitched by
    sin(pitch) = Δu / (1.5 ρ) (1.5 ρ: upper foot → midpoint of the lower two).
    """
    r, rho = plate.foot_radius, plate.foot_circumradius
    u_top = spec.face_distance + r - SQUEEZE  # upper foot centre
    if math.isinf(spec.side_radius):
        u_low = u_top
    else:
        y = rho * math.sqrt(3) / 2
        u_low = math.sqrt(u_top**2 - y**2)
    pitch = math.asin((u_top - u_low) / (1.5 * rho))
    # In the arm's vertical plane (u outward, w up): plate normal towards the object
    # n = (−cos, sin)(pitch), in-plane up e = (sin, cos)(pitch); the upper foot centre is
    # P0 = O_F + (contact_z − r) n + ρ e and the controlled point C = O_F + contact_z n.
    n = np.array([-math.cos(pitch), math.sin(pitch)])
    e = np.array([math.sin(pitch), math.cos(pitch)])
    c_minus_p0 = r * n - rho * e  # C − P0
    p0 = np.array([u_top, 0.0]) - np.array([0.0, c_minus_p0[1]])  # C at height 0
    o_f = p0 - (plate.contact_z - r) * n - rho * e
    return float(o_f[0]), float(o_f[1]), pitch


def arm_base_pose(i: int) -> RigidTransform:
    """X_WBase of arm ``i``: on the table at radius BASE_RADIUS, x axis towards the object."""
    theta = math.pi / 4 + i * math.pi / 2
    return RigidTransform(
        RollPitchYaw(0, 0, theta + math.pi),
        [BASE_RADIUS * math.cos(theta), BASE_RADIUS * math.sin(theta), 0.0],
    )


def object_default_height() -> float:
    """Object CoM height [m] at the default pose (bottom OBJECT_CLEARANCE above the table)."""
    return OBJECT_CLEARANCE + OBJECT_HEIGHT / 2


def add_plate_fingertip(
    plant: MultibodyPlant, instance, plate: FingertipPlate = PLATE, tip: Fingertip = FINGERTIP
) -> None:
    """Adds the ``fingertip`` body with the plate's three feet to arm ``instance``'s flange.

    Body frame ``tip.radius`` beyond the ee frame along z_ee (as the sphere's center), mass and
    inertia of the sphere ``tip``; collision geometry: the feet (friction ``tip.mu``), only
    registered when the plant has a SceneGraph (a controller's own model has no geometry).
    """
    inertia = SpatialInertia.SolidSphereWithMass(tip.mass, tip.radius)
    body = plant.AddRigidBody("fingertip", instance, inertia)
    plant.WeldFrames(
        plant.GetFrameByName("ee", instance),
        body.body_frame(),
        RigidTransform([0.0, 0.0, tip.radius]),
    )
    if not plant.geometry_source_is_registered():
        return
    friction = CoulombFriction(tip.mu, tip.mu)
    for k, center in enumerate(plate.foot_centers()):
        X_BG = RigidTransform(center)
        plant.RegisterCollisionGeometry(
            body, X_BG, Sphere(plate.foot_radius), f"fingertip_foot{k}", friction
        )
        plant.RegisterVisualGeometry(
            body, X_BG, Sphere(plate.foot_radius), f"fingertip_foot{k}_visual", [0.1, 0.1, 0.1, 1]
        )
    z_plate = plate.contact_z - plate.foot_radius - plate.plate_thickness / 2
    plant.RegisterVisualGeometry(
        body,
        RigidTransform([0.0, 0.0, z_plate]),
        Cylinder(plate.plate_circumradius, plate.plate_thickness),
        "fingertip_plate_visual",
        [0.6, 0.6, 0.65, 1],
    )
    z_stem = z_plate - plate.plate_thickness / 2  # plate back face; the stem runs to the flange
    plant.RegisterVisualGeometry(
        body,
        RigidTransform([0.0, 0.0, (z_stem - tip.radius) / 2]),
        Cylinder(0.008, z_stem + tip.radius),
        "fingertip_stem_visual",
        [0.6, 0.6, 0.65, 1],
    )


def add_lwr_hand(
    plant: MultibodyPlant,
    *,
    obj: str = "box",
    fingertip: str = "sphere",
    sampled_output_ports: bool = True,
) -> ModelParts:
    """Registry add function of ``lwr_hand`` (module docstring); ``obj``: "box" | "cylinder".

    ``fingertip``: "sphere" (one contact sphere) or "plate" (three feet, thesis Sec. 5.4.1).

    ``sampled_output_ports=False`` (discrete plants only): the plant's output ports are computed
    from the current state on demand instead of being sampled (contact results, reaction forces,
    accelerations stored) at every step; the step itself is the same. For a closed loop that
    reads only the state (the hand scenarios) it saves ≈ 15 % of the step.
    """
    spec = hand_object(obj)
    if fingertip not in FINGERTIP_KINDS:
        raise ConfigError(
            f"lwr_hand: unknown fingertip {fingertip!r}; valid: {FINGERTIP_KINDS}",
            key="fingertip",
            value=fingertip,
        )
    if plant.time_step() > 0:
        plant.SetUseSampledOutputPorts(sampled_output_ports)
    table_center = (0, 0, -TABLE_SIZE[2] / 2)  # top face at z = 0
    table_body = sdf.collision("top", sdf.box(TABLE_SIZE), table_center, mu_static=TABLE_MU)
    table_body += sdf.visual(
        "top_visual", sdf.box(TABLE_SIZE), table_center, rgba=(0.6, 0.45, 0.3, 1)
    )
    (table,) = Parser(plant).AddModelsFromString(
        sdf.model("table", [sdf.link("table", table_body)], static=True), "sdf"
    )
    object_body = (
        sdf.inertial(spec.mass, (0, 0, 0), spec.inertia)
        + sdf.collision("object_collision", spec.geometry, mu_static=OBJECT_MU)
        + sdf.visual("object_visual", spec.geometry, rgba=(0.3, 0.5, 0.9, 0.8))
    )
    (object_instance,) = Parser(plant).AddModelsFromString(
        sdf.model("object", [sdf.link("object", object_body)]), "sdf"
    )
    z_object = object_default_height()
    plant.SetDefaultFloatingBaseBodyPose(
        plant.GetBodyByName("object", object_instance), RigidTransform([0, 0, z_object])
    )
    # The fingertip frame (FINGERTIP.radius beyond the flange) such that the contact point
    # (FINGERTIP_CONTACT_OFFSET: sphere surface / the feet's plane) is SQUEEZE inside the side.
    if fingertip == "sphere":
        reach = BASE_RADIUS - (spec.face_distance + FINGERTIP_CONTACT_OFFSET[2] - SQUEEZE)
        q_arm = reach_posture(reach, z_object, FINGERTIP.radius)
    else:  # all three feet SQUEEZE inside (pitched on the cylinder, plate_grasp)
        u, dz, pitch = plate_grasp(spec)
        q_arm = reach_posture(BASE_RADIUS - u, z_object + dz, FINGERTIP.radius, pitch)
    instances = {"table": table, "object": object_instance}
    frame_names = {"object": ("object", object_instance)}
    for i in range(NUM_ARMS):
        name = f"arm{i}"
        if fingertip == "sphere":
            instances[name] = add_lwr_arm(
                plant, name, arm_base_pose(i), fingertip=FINGERTIP, default_q=q_arm
            )
        else:
            instances[name] = add_lwr_arm(
                plant, name, arm_base_pose(i), tool=False, default_q=q_arm
            )
            add_plate_fingertip(plant, instances[name])
        frame_names[f"{name}.fingertip"] = ("fingertip", instances[name])
        frame_names[f"{name}.ee"] = ("ee", instances[name])
    return ModelParts(
        instances=instances,
        frame_names=frame_names,
        default_q=None,  # the joints' and the free body's default positions
        description=(
            f"four LWR IV+ as a four-fingered hand ({fingertip} fingertips) holding a free {obj}"
            " (thesis Sec. 5.4)"
        ),
    )


def filter_arm_link_collisions(plant: MultibodyPlant, scene_graph: SceneGraph) -> int:
    """Removes every pair with an arm link's geometry from the contact candidates.

    In the hand experiments only the fingertips touch the object (and the object may fall on
    the table); the link capsules (radius ``LINK_RADIUS``) never reach another arm, the object
    or the table in the grasp postures, so checking their ≈ 650 pairs each step only costs
    time. The fingertip–object, fingertip–fingertip and object/fingertip–table pairs stay (a
    fingertip: the sphere or the plate's three feet, all on the body ``fingertip``).
    Call it on a finalized plant before a context is made.

    Returns:
        The number of collision candidate pairs left.
    """
    links = [
        plant.get_body(index)
        for i in range(NUM_ARMS)
        for index in plant.GetBodyIndices(plant.GetModelInstanceByName(f"arm{i}"))
        if plant.get_body(index).name() != "fingertip"
    ]
    inspector = scene_graph.model_inspector()
    everything = GeometrySet(inspector.GetAllGeometryIds())
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeBetween(
            plant.CollectRegisteredGeometries(links), everything
        )
    )
    return len(inspector.GetCollisionCandidates())


# This module's models: the registry (primo.models.registry.MODEL_REGISTRY) declares their names.
MODELS = {
    "lwr_hand": ModelEntry(
        add_lwr_hand, "four LWR IV+ as a four-fingered hand around a free object (Sec. 5.4)"
    ),
}
