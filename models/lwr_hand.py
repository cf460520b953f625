"""Four KUKA LWR IV+ on a table as a four-fingered hand around a free object (thesis Sec. 5.4).

Thesis setup (Sec. 5.4.1, Figs. 5.4–5.7): four LWR IV+ mounted on a table form "an enormous hand
with four fingers", treated as one underactuated system with 28 active joints and six virtual
joints for the free-floating object (Eq. 5.10–5.15); each end-effector is a triangular plate with
three rubber feet, with one controlled contact point per arm. Objects (both 0.3 m high): a
cylinder (3.0 kg, radius 0.15 m) and a box with an octagonal base (9.2 kg, side 0.2 m).

Model:

- instances ``arm0``..``arm3`` (:func:`models.lwr.add_lwr_arm`), ``object`` (a free body, 6 DoF,
  held only by simulated contact), ``table`` (static box, top face at z = 0).
- arm i's base is on the table at radius ``BASE_RADIUS`` from the object's axis, at azimuth
  45° + i·90°, its x axis pointing at the object; the fingertip (a rubber sphere standing in for
  the thesis' plate with rubber feet, see :class:`models.lwr.Fingertip`) pushes radially on the
  object's side at mid-height. For the octagonal box the four contacts are on four faces (face
  normals at 45° + i·90°).
- the object rests ``OBJECT_CLEARANCE`` above the table; ``default_q`` (the joints' and the free
  body's default positions) puts every fingertip ``SQUEEZE`` into the object's side, computed
  by closed-form planar inverse kinematics (:func:`reach_posture`), elbow up, flange horizontal.
- frames: ``arm{i}.fingertip`` (sphere center), ``arm{i}.ee`` (flange), ``object`` (body frame
  at the object's CoM).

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
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, SceneGraph
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from models import sdf
from models.lwr import (
    D_BASE_SHOULDER,
    D_ELBOW_WRIST,
    D_SHOULDER_ELBOW,
    D_WRIST_FLANGE,
    LWR_LINKS,
    Fingertip,
    add_lwr_arm,
)
from models.registry import ModelParts, register
from systems.errors import ConfigError, ModelError

NUM_ARMS = 4
BASE_RADIUS = 0.9  # [m] horizontal distance object axis → arm base (A1 axis)
OBJECT_CLEARANCE = 0.15  # [m] gap object bottom ↔ table top at the default pose
OBJECT_HEIGHT = 0.3  # [m] both thesis objects
SQUEEZE = 0.5e-3  # [m] fingertip penetration at default_q (contacts active at t = 0)
TABLE_SIZE = (1.8, 1.8, 0.05)  # [m]
TABLE_MU = 0.5
OBJECT_MU = 1.0  # with the fingertip's 1.0, Drake's combined μ = 2μ₁μ₂/(μ₁+μ₂) = 1.0
FINGERTIP = Fingertip()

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
        )
    raise ConfigError(
        f"lwr_hand: unknown obj {obj!r}; valid: 'box', 'cylinder'", key="obj", value=obj
    )


def reach_posture(x: float, z: float, tip_offset: float) -> np.ndarray:
    """LWR joint angles [rad] putting the point ``tip_offset`` beyond the flange at (x, 0, z).

    Closed-form planar IK in the arm's x–z plane (base frame; q1 = q3 = q5 = q7 = 0), elbow up,
    flange pointing along +x. With the joint axes of :mod:`models.lwr` (A2 −y, A4 +y, A6 −y)
    the link directions, measured from +z towards +x, are
    φ2 = −q2, φ4 = φ2 + q4, φ6 = φ4 − q6.

    Raises:
        ModelError: the point is out of reach or needs a joint beyond its limit.
    """
    a, b = D_SHOULDER_ELBOW, D_ELBOW_WRIST
    wx, wz = x - D_WRIST_FLANGE - tip_offset, z - D_BASE_SHOULDER  # wrist (A6) rel. to A2
    dist2 = wx * wx + wz * wz
    cos_q4 = (dist2 - a * a - b * b) / (2 * a * b)
    if abs(cos_q4) >= 1:
        raise ModelError(f"lwr_hand: point ({x:.3f}, {z:.3f}) m is out of the LWR's reach")
    q4 = math.acos(cos_q4)  # > 0: elbow up for a reach towards +x
    phi2 = math.atan2(wx, wz) - math.atan2(b * math.sin(q4), a + b * math.cos(q4))
    phi4 = phi2 + q4
    q = np.array([0.0, -phi2, 0.0, q4, 0.0, phi4 - math.pi / 2, 0.0])
    for link, angle in zip(LWR_LINKS, q):
        if abs(angle) > link.limit:
            raise ModelError(f"lwr_hand: {link.name} angle {angle:.3f} rad is beyond its limit")
    return q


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


def add_lwr_hand(
    plant: MultibodyPlant, *, obj: str = "box", sampled_output_ports: bool = True
) -> ModelParts:
    """Registry add function of ``lwr_hand`` (module docstring); ``obj``: "box" | "cylinder".

    ``sampled_output_ports=False`` (discrete plants only): the plant's output ports are computed
    from the current state on demand instead of being sampled (contact results, reaction forces,
    accelerations stored) at every step; the step itself is the same. For a closed loop that
    reads only the state (the hand scenarios) it saves ≈ 15 % of the step.
    """
    spec = hand_object(obj)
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
    reach = BASE_RADIUS - (spec.face_distance + FINGERTIP.radius - SQUEEZE)
    q_arm = reach_posture(reach, z_object, FINGERTIP.radius)
    instances = {"table": table, "object": object_instance}
    frame_names = {"object": ("object", object_instance)}
    for i in range(NUM_ARMS):
        name = f"arm{i}"
        instances[name] = add_lwr_arm(
            plant, name, arm_base_pose(i), fingertip=FINGERTIP, default_q=q_arm
        )
        frame_names[f"{name}.fingertip"] = ("fingertip", instances[name])
        frame_names[f"{name}.ee"] = ("ee", instances[name])
    return ModelParts(
        instances=instances,
        frame_names=frame_names,
        default_q=None,  # the joints' and the free body's default positions
        description=f"four LWR IV+ as a four-fingered hand holding a free {obj} (thesis Sec. 5.4)",
    )


def filter_arm_link_collisions(plant: MultibodyPlant, scene_graph: SceneGraph) -> int:
    """Removes every pair with an arm link's geometry from the contact candidates.

    In the hand experiments only the fingertips touch the object (and the object may fall on
    the table); the link capsules (radius ``LINK_RADIUS``) never reach another arm, the object
    or the table in the grasp postures, so checking their ≈ 650 pairs each step only costs
    time. The fingertip–object, fingertip–fingertip and object/fingertip–table pairs stay.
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


register(
    "lwr_hand", add_lwr_hand, "four LWR IV+ as a four-fingered hand around a free object (Sec. 5.4)"
)
