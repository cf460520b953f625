"""ANYmal B quadruped (thesis sec. 5.5) from the installed ``example-robot-data`` package.

The thesis's platform is "the ANYbotics quadruped robot, ANYmal ... a torque-controlled robot
with 12 actuated joints" (sec. 5.5.1, 2018/19, i.e. ANYmal B); the package ships
``anymal_b_simple_description`` (upstream github.com/ANYbotics/anymal_b_simple_description,
BSD-3), which is what this module loads. Its URDF is read from the package at run time (no
copy in the repo), edited in memory and parsed with ``Parser.AddModelsFromString``:

- **Inertia repair.** Every ``<inertia>`` that is not physically valid (a principal moment
  < 0 or a violated triangle inequality) is replaced by the closest valid one, see
  :func:`closest_valid_inertia`. In example-robot-data 6.0 exactly one link fails: ``base``
  (a 1e-6 kg placeholder because "KDL cannot have inertia on the base link"; the torso inertia
  sits on the welded link ``base_inertia``), whose matrix has all six entries 1e-6 kg·m²
  (principal moments 0, 0, 3e-6: rank one). It becomes 1e-6·(I + 11ᵀ/3) [kg·m²] (moments 1, 1,
  2 ·1e-6 plus a 1e-6·trace margin); its mass (1e-6 kg) and CoM (origin) are kept. Without the
  repair Drake logs "did not pass the test CouldBePhysicallyValid()".
- **Collision geometry.** The URDF's collision primitives (bumpers, actuator cylinders, leg
  boxes) are removed; the model keeps one box on the torso (the URDF's main-body box,
  0.531×0.27×0.24 m) and the URDF's foot spheres (r = 0.031 m, centre 0.02325 m above the
  ``*_FOOT`` link frame), all with Coulomb friction ``mu`` (default 0.8, the URDF's Gazebo
  ``mu1``/``mu2``). The thesis treats the feet as point contacts (sec. 5.5.1).
- **Visuals.** ``visuals="mesh"`` keeps the package's ``.dae`` meshes (resolved through the
  ``example-robot-data`` package registered in the parser's ``PackageMap``; Drake loads
  them without a warning). ``visuals="primitive"`` replaces them by the URDF's original
  collision primitives, for viewers that cannot read COLLADA.
- **Torso mass scale** (``base_mass_scale``, default 1: the URDF as shipped). The torso is the
  two welded links ``base`` (the 1e-6 kg placeholder) and ``base_inertia`` (16.79 kg); both get
  their ``<mass>`` and ``<inertia>`` (about their CoM, which is kept) multiplied by the scale,
  i.e. a uniformly denser torso, as Drake's ``RigidBody.SetMass`` does (it keeps the unit
  inertia). It is applied to the URDF text, so it is the plant's *default* mass and every
  context the plant creates sees it (a controller's model with a torso mass error, e.g.
  ``primo.diagrams.anymal.schema``' ``controller.base_mass_error``).
- **Actuators.** The URDF has no ``<transmission>``, so Drake makes no actuators; one
  :class:`JointActuator` per revolute joint is added here, in the URDF (= Drake ``q``) order
  LF, RF, LH, RH × HAA, HFE, KFE, with the URDF's ``effort`` limit (80 N·m; the URDF's
  ``command_effort`` is 40 N·m). Position (±9.42 rad) and velocity (15 rad/s) limits come
  from the URDF through Drake's parser.

Scenes (``scene=``):

- ``"flat"``: horizontal ground (instance ``"ground"``, a 20 m box with its top surface at z = 0).
- ``"ramp"``: thesis sec. 5.5.3, "the robot stands on a slope ramp with inclined contact
  surfaces of 45 degrees each". The thesis does not say how the feet are split over the two
  surfaces. We model a V-shaped valley (instance ``"ramp"``) made of two 45° slabs (boxes) whose
  union is the solid z < |y| near the robot (``ramp_split="lateral"``, default: the left feet on the
  surface rising towards +y, the right feet on the one rising towards −y, the valley runs along
  x). Reason: the experiment makes the torso compliant in x and stiff in y and z; along the
  valley (x) the surfaces only resist by friction, across it (y, z) the geometry constrains
  the torso. ``ramp_split="longitudinal"`` gives the other reading (z < |x|: front feet on
  the surface rising towards +x, hind feet on the one rising towards −x). With mu = 0.8 <
  tan 45° a foot cannot hold by vertical force alone, which is why "commanding zero contact
  forces ... the robot fails to maintain contact on the ramp" (sec. 5.5.3).

Default pose: the package's SRDF ``standing`` joint angles (HAA ∓0.1, HFE ±0.7, KFE ∓1 rad),
base upright at x = y = 0 with the height computed so that every foot sphere touches its
contact surface (signed distance 0).

Frames: ``"base"`` (torso link frame), ``"LF_FOOT"``, ``"RF_FOOT"``, ``"LH_FOOT"``,
``"RH_FOOT"`` (foot sphere centres, frames ``<leg>_FOOT_center`` on the ``<leg>_FOOT`` links,
axes parallel to them), and the contact surface frames (z axis = outward surface normal,
origin on the surface): ``"ground"`` (flat) or ``"ramp_left"``/``"ramp_right"`` (lateral) /
``"ramp_front"``/``"ramp_hind"`` (longitudinal).
"""

from __future__ import annotations

import functools
import importlib.metadata
import site
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame

from primo.models import sdf
from primo.models.registry import ModelEntry, ModelParts
from primo.systems.core.errors import ConfigError, ModelError

PACKAGE_NAME = "example-robot-data"  # the name the URDF's package:// URIs use
DISTRIBUTION_NAME = "example-robot-data"  # the pip distribution that installs it
URDF_RELATIVE_PATH = "robots/anymal_b_simple_description/robots/anymal.urdf"

LEGS = ("LF", "RF", "LH", "RH")
JOINT_NAMES = tuple(f"{leg}_{j}" for leg in LEGS for j in ("HAA", "HFE", "KFE"))

FOOT_SPHERE_RADIUS = 0.031  # [m] URDF <LEG>_FOOT collision sphere
FOOT_SPHERE_OFFSET = (0.0, 0.0, 0.02325)  # [m] sphere centre in the <LEG>_FOOT link frame
TORSO_BOX_SIZE = (0.531, 0.27, 0.24)  # [m] URDF base "Main Body" collision box
TORSO_BOX_OFFSET = (0.0, 0.0, 0.08)  # [m] its centre in the base frame
TORSO_LINKS = ("base", "base_inertia")  # welded: the torso (its mass sits on base_inertia)
DEFAULT_MU = 0.8  # URDF Gazebo <mu1>/<mu2> of the feet
RAMP_ANGLE = np.pi / 4  # [rad] thesis sec. 5.5.3, "inclined contact surfaces of 45 degrees each"

# SRDF group_state "standing" of anymal_b_simple_description (srdf/anymal.srdf) [rad].
STANDING_JOINT_ANGLES = {
    "LF_HAA": -0.1, "LF_HFE": 0.7, "LF_KFE": -1.0,
    "RF_HAA": 0.1, "RF_HFE": 0.7, "RF_KFE": -1.0,
    "LH_HAA": -0.1, "LH_HFE": -0.7, "LH_KFE": 1.0,
    "RH_HAA": 0.1, "RH_HFE": -0.7, "RH_KFE": 1.0,
}  # fmt: skip

DRAKE_NS = "http://drake.mit.edu"
ET.register_namespace("drake", DRAKE_NS)


# --------------------------------------------------------------------------------------------
# Locating the package.
# --------------------------------------------------------------------------------------------


def _candidate_roots() -> list[Path]:
    roots: list[Path] = []
    try:
        dist = importlib.metadata.distribution(DISTRIBUTION_NAME)
    except importlib.metadata.PackageNotFoundError:
        dist = None
    if dist is not None:
        for file in dist.files or ():
            if str(file).replace("\\", "/").endswith("share/example-robot-data/package.xml"):
                roots.append(Path(dist.locate_file(file)).parent)
    site_dirs = [sysconfig.get_paths().get(key) for key in ("purelib", "platlib")]
    site_dirs += list(site.getsitepackages()) + [site.getusersitepackages()]
    for directory in site_dirs:
        if directory:
            roots.append(Path(directory) / "cmeel.prefix" / "share" / "example-robot-data")
    return roots


@functools.lru_cache(maxsize=1)
def package_path() -> Path:
    """The installed ``example-robot-data`` share directory (the ``package://`` root).

    Found from the pip distribution's file list (``importlib.metadata``), falling back to the
    ``cmeel.prefix`` folder in the interpreter's site-packages directories.

    Raises:
        ModelError: the package is not installed.
    """
    for root in _candidate_roots():
        if (root / URDF_RELATIVE_PATH).is_file():
            return root.resolve()
    raise ModelError(
        f"anymal: the pip package {DISTRIBUTION_NAME!r} is not installed "
        f"(looked for {URDF_RELATIVE_PATH} under cmeel.prefix/share/example-robot-data)"
    )


def urdf_path() -> Path:
    """Path of the ANYmal B URDF inside the installed package."""
    return package_path() / URDF_RELATIVE_PATH


# --------------------------------------------------------------------------------------------
# Inertia repair.
# --------------------------------------------------------------------------------------------

_INERTIA_KEYS = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")


def inertia_matrix(values: dict[str, float]) -> np.ndarray:
    """3×3 rotational inertia [kg·m²] from URDF ``<inertia>`` attributes."""
    ixx, iyy, izz, ixy, ixz, iyz = (float(values[k]) for k in _INERTIA_KEYS)
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def is_valid_inertia(inertia: np.ndarray, rel_tol: float = 1e-12) -> bool:
    """Whether a symmetric 3×3 inertia has moments ≥ 0 satisfying the triangle inequality."""
    d = np.sort(np.linalg.eigvalsh(inertia))
    tol = rel_tol * max(float(np.trace(inertia)), 0.0)
    return bool(d[0] >= -tol and d[0] + d[1] >= d[2] - tol)


def closest_valid_inertia(inertia: np.ndarray, margin: float = 1e-6) -> np.ndarray:
    """The physically valid inertia closest (Frobenius norm) to ``inertia`` [kg·m²].

    Eigen-decomposes I = R diag(d) Rᵀ, keeps the principal axes R and projects the principal
    moments d (sorted d₁ ≤ d₂ ≤ d₃) onto the valid set {dᵢ ≥ 0, d₁ + d₂ ≥ d₃}: a violated
    triangle inequality is fixed by moving d along (1, 1, −1)/√3 (the normal of that face) by
    the violation plus ``margin``·trace (so round-off cannot make it fail again); negative
    moments are then clipped to zero (repeated until valid). Mass and CoM are untouched.
    """
    d, R = np.linalg.eigh(0.5 * (inertia + inertia.T))  # ascending d
    trace = max(float(np.sum(np.abs(d))), np.finfo(float).tiny)
    for _ in range(10):
        violation = d[2] - d[0] - d[1]
        if violation > -margin * trace:
            t = (violation + margin * trace) / 3.0
            d = d + t * np.array([1.0, 1.0, -1.0])
        d = np.maximum(d, 0.0)
        order = np.argsort(d)
        d, R = d[order], R[:, order]
        if d[0] + d[1] >= d[2]:
            break
    return R @ np.diag(d) @ R.T


# --------------------------------------------------------------------------------------------
# URDF editing.
# --------------------------------------------------------------------------------------------


def _origin(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> ET.Element:
    return ET.Element(
        "origin",
        xyz=" ".join(f"{v:.17g}" for v in xyz),
        rpy=" ".join(f"{v:.17g}" for v in rpy),
    )


def _friction_collision(name: str, geometry: ET.Element, xyz, mu: float) -> ET.Element:
    element = ET.Element("collision", name=name)
    element.append(_origin(xyz))
    wrapper = ET.SubElement(element, "geometry")
    wrapper.append(geometry)
    props = ET.SubElement(element, f"{{{DRAKE_NS}}}proximity_properties")
    ET.SubElement(props, f"{{{DRAKE_NS}}}mu_static", value=f"{mu:.17g}")
    ET.SubElement(props, f"{{{DRAKE_NS}}}mu_dynamic", value=f"{mu:.17g}")
    return element


def _scale_inertial(link: ET.Element, scale: float) -> None:
    """Multiplies a link's ``<mass>`` and ``<inertia>`` by ``scale`` (CoM ``<origin>`` kept)."""
    mass = link.find("inertial/mass")
    mass.set("value", f"{float(mass.get('value')) * scale:.17g}")
    inertia = link.find("inertial/inertia")
    for key in _INERTIA_KEYS:
        inertia.set(key, f"{float(inertia.get(key)) * scale:.17g}")


@functools.lru_cache(maxsize=8)
def _edited_urdf(
    mu: float, visuals: str, base_mass_scale: float = 1.0
) -> tuple[str, tuple[tuple[str, tuple, tuple], ...]]:
    tree = ET.parse(urdf_path())
    robot = tree.getroot()
    repaired = []
    for link in robot.findall("link"):
        name = link.get("name")
        inertia = link.find("inertial/inertia")
        if inertia is not None:
            old = inertia_matrix(inertia.attrib)
            if not is_valid_inertia(old):
                new = closest_valid_inertia(old)
                entries = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]
                for key, (i, j) in zip(_INERTIA_KEYS, entries):
                    inertia.set(key, f"{new[i, j]:.17g}")
                repaired.append((name, tuple(old.ravel()), tuple(new.ravel())))
        if name in TORSO_LINKS and base_mass_scale != 1.0:  # 1: the shipped text, untouched
            _scale_inertial(link, base_mass_scale)
        collisions = link.findall("collision")
        for element in collisions:
            link.remove(element)
        if visuals == "primitive":
            for element in link.findall("visual"):
                if element.find("geometry/mesh") is not None:
                    link.remove(element)
            for k, element in enumerate(collisions):
                shape = element.find("geometry")
                if shape is None or shape.find("mesh") is not None:
                    continue
                new_visual = ET.SubElement(link, "visual", name=f"{name}_primitive_{k}")
                if element.find("origin") is not None:
                    new_visual.append(element.find("origin"))
                new_visual.append(shape)
                ET.SubElement(new_visual, "material", name="anymal_material")
        if name == "base":
            link.append(
                _friction_collision(
                    "torso_box",
                    ET.Element("box", size=" ".join(f"{v:.17g}" for v in TORSO_BOX_SIZE)),
                    TORSO_BOX_OFFSET,
                    mu,
                )
            )
        if name in {f"{leg}_FOOT" for leg in LEGS}:
            link.append(
                _friction_collision(
                    f"{name}_sphere",
                    ET.Element("sphere", radius=f"{FOOT_SPHERE_RADIUS:.17g}"),
                    FOOT_SPHERE_OFFSET,
                    mu,
                )
            )
    return ET.tostring(robot, encoding="unicode"), tuple(repaired)


def anymal_urdf_text(
    mu: float = DEFAULT_MU, visuals: str = "mesh", base_mass_scale: float = 1.0
) -> str:
    """The package's ANYmal B URDF with the edits described in the module docstring."""
    return _edited_urdf(float(mu), visuals, float(base_mass_scale))[0]


def repaired_inertias() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``link → (shipped inertia, repaired inertia)`` [kg·m²] for every repaired link."""
    return {
        name: (np.reshape(old, (3, 3)), np.reshape(new, (3, 3)))
        for name, old, new in _edited_urdf(DEFAULT_MU, "mesh")[1]
    }


def urdf_effort_limits() -> dict[str, float]:
    """``joint → effort limit`` [N·m] of the 12 revolute joints, read from the URDF."""
    robot = ET.parse(urdf_path()).getroot()
    limits = {}
    for joint in robot.findall("joint"):
        if joint.get("type") == "revolute":
            limits[joint.get("name")] = float(joint.find("limit").get("effort"))
    return limits


def _parse_robot(plant: MultibodyPlant, mu: float, visuals: str, base_mass_scale: float = 1.0):
    parser = Parser(plant)
    package_map = parser.package_map()
    if not package_map.Contains(PACKAGE_NAME):
        package_map.Add(PACKAGE_NAME, str(package_path()))
    urdf = anymal_urdf_text(mu, visuals, base_mass_scale)
    (instance,) = parser.AddModelsFromString(urdf, "urdf")
    efforts = urdf_effort_limits()
    if sorted(efforts) != sorted(JOINT_NAMES):
        raise ModelError(
            f"anymal: expected revolute joints {JOINT_NAMES}, URDF has {sorted(efforts)}"
        )
    if plant.GetJointActuatorIndices(instance):  # a future URDF with <transmission>s
        raise ModelError("anymal: the URDF now defines actuators; revisit models/anymal.py")
    for joint_name in JOINT_NAMES:  # URDF order = Drake's depth-first q order
        joint = plant.GetJointByName(joint_name, instance)
        plant.AddJointActuator(joint_name, joint, efforts[joint_name])
    for leg in LEGS:
        foot = plant.GetBodyByName(f"{leg}_FOOT", instance)
        X_FC = RigidTransform(FOOT_SPHERE_OFFSET)  # foot link frame → sphere centre
        plant.AddFrame(FixedOffsetFrame(f"{leg}_FOOT_center", foot.body_frame(), X_FC))
    return instance


@functools.lru_cache(maxsize=1)
def _feet_in_base() -> dict[str, np.ndarray]:
    """Foot sphere centres p_BF [m] in the base frame at the standing joint angles."""
    plant = MultibodyPlant(0.0)
    instance = _parse_robot(plant, DEFAULT_MU, "mesh")
    plant.Finalize()
    context = plant.CreateDefaultContext()
    for name, angle in STANDING_JOINT_ANGLES.items():
        plant.GetJointByName(name, instance).set_angle(context, angle)
    base = plant.GetBodyByName("base", instance).body_frame()
    return {
        leg: plant.GetFrameByName(f"{leg}_FOOT_center", instance)
        .CalcPose(context, base)
        .translation()
        .copy()
        for leg in LEGS
    }


# --------------------------------------------------------------------------------------------
# Scenes.
# --------------------------------------------------------------------------------------------


def contact_surfaces(scene: str = "flat", ramp_split: str = "lateral") -> dict[str, tuple]:
    """``surface name → (unit normal n_W, point on surface p_W, legs on it)`` of a scene [m]."""
    if scene == "flat":
        return {"ground": (np.array([0.0, 0.0, 1.0]), np.zeros(3), LEGS)}
    if scene != "ramp":
        raise ConfigError(
            f"anymal: unknown scene {scene!r}; valid: flat, ramp", key="scene", value=scene
        )
    s, c = np.sin(RAMP_ANGLE), np.cos(RAMP_ANGLE)
    if ramp_split == "lateral":
        return {
            "ramp_left": (np.array([0.0, -s, c]), np.zeros(3), ("LF", "LH")),
            "ramp_right": (np.array([0.0, s, c]), np.zeros(3), ("RF", "RH")),
        }
    if ramp_split == "longitudinal":
        return {
            "ramp_front": (np.array([-s, 0.0, c]), np.zeros(3), ("LF", "RF")),
            "ramp_hind": (np.array([s, 0.0, c]), np.zeros(3), ("LH", "RH")),
        }
    raise ConfigError(
        f"anymal: unknown ramp_split {ramp_split!r}; valid: lateral, longitudinal",
        key="ramp_split",
        value=ramp_split,
    )


def _surface_rpy(normal: np.ndarray) -> tuple[float, float, float]:
    # A roll about x (normal in the y-z plane) or a pitch about y (normal in the x-z plane)
    # that turns the link's +z into the surface normal.
    return (float(np.arctan2(-normal[1], normal[2])), float(np.arctan2(normal[0], normal[2])), 0.0)


def _scene_sdf(name: str, surfaces: dict[str, tuple], mu: float) -> str:
    # Boxes, not half-spaces: Drake warns when a rigid half-space is registered with a
    # SceneGraph ("not currently supported for deformable contact"). Each box's top face lies
    # on its surface (link frame z = outward normal). A ramp box reaches 0.25 m past the valley
    # line, below the other surface, so the union has no gap at the valley; it stays inside the
    # solid z < |y| (or z < |x|), so it adds no contact surface.
    elements = []
    for surface, (normal, point, _) in surfaces.items():
        if surface == "ground":
            size, center = (20.0, 20.0, 1.0), (0.0, 0.0, -0.5)  # [m]
        else:
            up_slope, past_valley, thickness, along = 2.0, 0.25, 0.5, 4.0  # [m]
            offset = 0.5 * (up_slope - past_valley)
            side = 1.0 if surface in ("ramp_left", "ramp_front") else -1.0
            if surface in ("ramp_left", "ramp_right"):
                size = (along, up_slope + past_valley, thickness)
                center = (0.0, side * offset, -thickness / 2)
            else:
                size = (up_slope + past_valley, along, thickness)
                center = (side * offset, 0.0, -thickness / 2)
        body = sdf.collision(
            f"{surface}_box", sdf.box(size), xyz=center, mu_static=mu
        ) + sdf.visual(f"{surface}_visual", sdf.box(size), xyz=center, rgba=(0.55, 0.5, 0.45, 1.0))
        elements.append(sdf.link(surface, body, xyz=point, rpy=_surface_rpy(normal)))
    return sdf.model(name, elements, static=True)


def add_anymal(
    plant: MultibodyPlant,
    *,
    scene: str = "flat",
    ramp_split: str = "lateral",
    mu: float = DEFAULT_MU,
    visuals: str = "mesh",
    base_mass_scale: float = 1.0,
) -> ModelParts:
    """Adds ANYmal B and its contact scene to ``plant`` (see the module docstring).

    Args:
        plant: an unfinalized plant.
        scene: ``"flat"`` (horizontal ground) or ``"ramp"`` (two 45° surfaces, sec. 5.5.3).
        ramp_split: which feet stand on which ramp surface: ``"lateral"`` (left/right) or
            ``"longitudinal"`` (front/hind).
        mu: Coulomb friction coefficient of feet, torso and scene (Drake combines two equal
            coefficients to the same value).
        visuals: ``"mesh"`` (package ``.dae`` meshes) or ``"primitive"`` (URDF primitives).
        base_mass_scale: factor on the torso's mass and inertia (module docstring) [-], > 0;
            1 keeps the URDF's.

    Raises:
        ConfigError: an unknown ``scene``, ``ramp_split`` or ``visuals``, ``mu`` ≤ 0 or
            ``base_mass_scale`` ≤ 0.
        ModelError: the package is not installed or its URDF is not the expected ANYmal.
    """
    if visuals not in ("mesh", "primitive"):
        raise ConfigError(
            f"anymal: unknown visuals {visuals!r}; valid: mesh, primitive",
            key="visuals",
            value=visuals,
        )
    if not (np.isfinite(mu) and mu > 0):
        raise ConfigError(
            f"anymal: friction coefficient mu must be > 0, got {mu!r}", key="mu", value=mu
        )
    if not (np.isfinite(base_mass_scale) and base_mass_scale > 0):
        raise ConfigError(
            f"anymal: base_mass_scale must be > 0, got {base_mass_scale!r}",
            key="base_mass_scale",
            value=base_mass_scale,
        )
    surfaces = contact_surfaces(scene, ramp_split)
    instance = _parse_robot(plant, float(mu), visuals, float(base_mass_scale))
    scene_name = "ground" if scene == "flat" else "ramp"
    scene_text = _scene_sdf(scene_name, surfaces, mu)
    (scene_instance,) = Parser(plant).AddModelsFromString(scene_text, "sdf")

    # Base height h so that each foot sphere (centre p_W = (0, 0, h) + p_BF) has signed distance
    # n·(p_W − o) − r = 0 to its surface (n, o): h = (r − n·(p_BF − o)) / n_z.
    feet = _feet_in_base()
    heights = [
        (FOOT_SPHERE_RADIUS - normal @ (feet[leg] - point)) / normal[2]
        for normal, point, legs in surfaces.values()
        for leg in legs
    ]
    if np.ptp(heights) > 1e-9:
        raise ModelError(f"anymal: standing pose does not touch all surfaces at once: {heights}")
    base_height = float(np.mean(heights))  # [m]
    plant.SetDefaultFloatingBaseBodyPose(
        plant.GetBodyByName("base", instance), RigidTransform([0.0, 0.0, base_height])
    )
    for name, angle in STANDING_JOINT_ANGLES.items():
        plant.GetMutableJointByName(name, instance).set_default_angle(angle)

    frame_names = {"base": ("base", instance)}
    frame_names.update({f"{leg}_FOOT": (f"{leg}_FOOT_center", instance) for leg in LEGS})
    frame_names.update({surface: (surface, scene_instance) for surface in surfaces})
    return ModelParts(
        instances={"anymal": instance, scene_name: scene_instance},
        frame_names=frame_names,
        default_q=None,  # the defaults set above (quaternion first, Drake's convention)
        description=f"ANYmal B quadruped (example-robot-data), {scene} scene",
    )


def add_anymal_ramp(plant: MultibodyPlant, **options) -> ModelParts:
    """Registry add function of ``anymal_ramp``: ANYmal standing on the two 45° surfaces."""
    return add_anymal(plant, scene="ramp", **options)


# This module's models: the registry (primo.models.registry.MODEL_REGISTRY) declares their names.
MODELS = {
    "anymal": ModelEntry(
        add_anymal, "ANYmal B quadruped, 12 actuated joints, flat ground or 45° ramp (sec. 5.5)"
    ),
    "anymal_ramp": ModelEntry(
        add_anymal_ramp, "ANYmal B on the two 45° inclined contact surfaces (sec. 5.5.3)"
    ),
}
