"""``coman_upper``: the COMAN humanoid's 11-DOF upper body on a fixed pelvis (thesis Sec. 3.3).

Thesis Sec. 3.3 simulates "the 11 DOF upper body" of COMAN with "the residual body ... static"
and the upper body "attached to a fixed base", 2 rad/s velocity limit on every joint, external
forces on the CoM of the right forearm ("most distal body part of the kinematic chain").

Source of the numbers: the public COMAN Gazebo model of IIT (ADVR Humanoids),
``ADVRHumanoids/iit-coman-ros-pkg``, file ``coman_gazebo/database/coman_no_forearms/coman.sdf``
(commit 025f152d92ca325c8071bd5d56f9ab280da09fe5) — the COMAN with 4-DOF arms (no forearm
rotation or wrist joints), i.e. exactly 3 waist + 2 × 4 arm joints = 11 DOF. In that file all
link frames have the pelvis orientation at q = 0 and joint axes are given in that frame, so the
link origins below are positions in the pelvis frame P [m]. Joint names follow the later
``coman_gazebo/database/coman/coman.sdf`` of the same repository (commit 0700979c), which swaps
the names of the first two waist joints and links of the ``coman_no_forearms`` file (there the
inclined-axis joint is called WaistSag and its child DWS). Chain, axes and limits are the same in
both files; the later file's torso is 0.59 kg heavier (a depth camera), we keep the
4-DOF-arm file's 6.36172 kg.

Kinematics (pelvis P = ``base_link``, x forward, y left, z up):

- ``WaistLat``: base_link → ``DWL`` at (0.0202815, 0, 0.119121), axis (0.939693, 0, 0.34202),
  limits [-0.5236, 0.5235] rad;
- ``WaistSag``: ``DWL`` → ``DWS`` at (0.0202815, 0, 0.119121), axis y, [-0.3491, 0.8727];
- ``WaistYaw``: ``DWS`` → ``DWYTorso`` at (0.0202815, 0, 0.166621), axis z, [-1.3963, 1.3962];
- ``RShSag``: ``DWYTorso`` → ``RShp`` at (0.005305, -0.0825, 0.324329), axis y, [-3.4034, 1.6581];
- ``RShLat``: ``RShp`` → ``RShr`` at (0.005305, -0.1558, 0.324329), axis x, [-2.094, 0.31415];
- ``RShYaw``: ``RShr`` → ``RShy`` at (0.005305, -0.1558, 0.279521), axis z, [-1.5708, 1.5708];
- ``RElbj``: ``RShy`` → ``RElb`` at (0.020305, -0.1558, 0.144329), axis y, [-2.3562, 0].

The left arm (``LShSag`` ... ``LElbj``, links ``LShp`` ... ``LElb``) is the mirror image
(y → -y; the limits of the x-axis joint ``LShLat`` are [-0.31415, 2.094]). The waist-roll axis is
inclined by 20° from x, as on the robot. The pelvis is at 0.521 m above the ground (the model
pose in the source file), welded to the world at ``X_WP = (0, 0, 0.521)`` by default.

Key lengths (from the link origins): shoulder half-width 0.1558 m (y of ``RShr``), waist-to-
shoulder height 0.205208 m (z of ``RShp`` minus z of ``DWL``), upper arm 0.180624 m
(``RShr`` origin to the elbow axis, hypot(0.015, 0.18)), forearm 0.195257 m (elbow to ``ee``).

Dynamics: masses [kg], CoM [m] and inertias about the CoM [kg·m²] are those of the source file
(total 16.0464 kg including the welded pelvis 1.81087 kg; arm 3.286959 kg each). The effort limit
50 N·m of every upper-body joint is the source file's. The velocity limit is the thesis' 2 rad/s
(Sec. 3.3; the source file's hardware value is 4 rad/s). The source file's Gazebo joint damping
(3 N·m·s/rad) and the series-elastic actuator dynamics of the thesis' Robotran model are not
modelled by default; ``damping`` sets a viscous joint damping.

Choices where the source gives nothing: the forearm tip (frame ``ee``) is placed at the wrist
centre of the full ``coman/coman.sdf`` model (``RWrMot2`` origin, 0.19468 m below and 0.015 m
behind the elbow axis), since the 4-DOF-arm file has no wrist; visual geometry is simple
capsules/boxes (the meshes are not installed) and there is no collision geometry (the thesis'
upper-body experiments have no contact, and self-contact of the fixed-base model would only add
spurious forces).

Task frames: ``ee`` (right forearm tip, on ``RElb``), ``r_forearm_com`` (CoM of ``RElb``, where
the Sec. 3.3 disturbance force acts), ``torso`` (the ``DWYTorso`` body frame), ``l_ee`` (left
forearm tip), ``pelvis``.

``default_q``: torso upright, both arms hanging slightly abducted (ShLat ∓0.17 rad, the source
file's initial configuration), shoulders slightly forward (ShSag -0.2 rad) and elbows bent by
0.6 rad — inside all limits, away from the stretched elbow (RElbj = 0, where the forearm-tip
position loses rank) and from ShLat = ±π/2 (where the ShYaw and ShSag axes align).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from primo.models import sdf
from primo.models.registry import ModelEntry, ModelParts
from primo.systems.core.errors import ConfigError

PELVIS_HEIGHT = 0.521  # [m] pelvis above the ground (source model pose)
EFFORT_LIMIT = 50.0  # [N·m] source file, every upper-body joint
VELOCITY_LIMIT = 2.0  # [rad/s] thesis Sec. 3.3
FOREARM_TIP_IN_ELBOW = (-0.015, 0.0, -0.19468)  # [m] wrist centre of coman/coman.sdf in RElb


@dataclass(frozen=True)
class ComanLink:
    """One link of the source file: origin in the pelvis frame, inertial in the link frame."""

    name: str
    origin: tuple[float, float, float]  # [m] in P at q = 0
    mass: float  # [kg]
    com: tuple[float, float, float]  # [m] in the link frame
    inertia: tuple[float, float, float, float, float, float]  # ixx iyy izz ixy ixz iyz [kg·m²]


@dataclass(frozen=True)
class ComanJoint:
    """One revolute joint: name, parent and child link, axis (in P), limits [rad]."""

    name: str
    parent: str
    child: str
    axis: tuple[float, float, float]
    lower: float
    upper: float


PELVIS = ComanLink(
    "base_link",
    (0.0, 0.0, 0.0),
    1.81087,
    (-0.026643, -0.0006165, 0.0525846),
    (0.00510542, 0.00626406, 0.00247385, -5.99912e-05, 0.00168814, 1.66922e-05),
)
WAIST_LINKS = (
    ComanLink(
        "DWL",
        (0.0202815, 0.0, 0.119121),
        0.545888,
        (0.000429997, -0.00976503, 0.0330112),
        (0.000971266, 0.000746867, 0.000621962, -7.21012e-07, 1.14401e-06, -0.000174509),
    ),
    ComanLink(
        "DWS",
        (0.0202815, 0.0, 0.119121),
        0.753984,
        (-0.00212734, 0.00335752, -0.00100769),
        (0.000340933, 0.000395819, 0.000374498, -6.212e-06, -1.38635e-06, 1.44302e-06),
    ),
    ComanLink(
        "DWYTorso",
        (0.0202815, 0.0, 0.166621),
        6.36172,
        (-0.0358501, 1.8286e-05, 0.117557),
        (0.0340893, 0.0301174, 0.0252966, -9.83086e-06, -0.000756493, 6.24438e-06),
    ),
)
WAIST_JOINTS = (
    ComanJoint("WaistLat", "base_link", "DWL", (0.939693, 0.0, 0.34202), -0.5236, 0.5235),
    ComanJoint("WaistSag", "DWL", "DWS", (0.0, 1.0, 0.0), -0.3491, 0.8727),
    ComanJoint("WaistYaw", "DWS", "DWYTorso", (0.0, 0.0, 1.0), -1.3963, 1.3962),
)
# Right arm; the left arm is its mirror image (see _mirror_link / _mirror_joint).
RIGHT_ARM_LINKS = (
    ComanLink(
        "RShp",
        (0.005305, -0.0825, 0.324329),
        0.567822,
        (0.00995006, -0.038682, 0.000164469),
        (0.000783375, 0.000633999, 0.00100805, 0.000190358, -3.00377e-06, 4.38408e-06),
    ),
    ComanLink(
        "RShr",
        (0.005305, -0.1558, 0.324329),
        0.776838,
        (-0.00389367, 2.20222e-06, -0.0048616),
        (0.000458129, 0.000430892, 0.000341749, -2.41111e-07, 9.25212e-06, -4.7217e-07),
    ),
    ComanLink(
        "RShy",
        (0.005305, -0.1558, 0.279521),
        1.04623,
        (0.00227142, -0.00710915, -0.0574552),
        (0.00309346, 0.00291816, 0.000808304, 6.67028e-05, 0.000302223, -0.000526637),
    ),
    ComanLink(
        "RElb",
        (0.020305, -0.1558, 0.144329),
        0.896069,
        (-0.00486569, -0.000660325, -0.0402808),
        (0.00425727, 0.00434716, 0.00029761, 2.22737e-06, -0.000367138, 2.12396e-05),
    ),
)
RIGHT_ARM_JOINTS = (
    ComanJoint("RShSag", "DWYTorso", "RShp", (0.0, 1.0, 0.0), -3.4034, 1.6581),
    ComanJoint("RShLat", "RShp", "RShr", (1.0, 0.0, 0.0), -2.094, 0.31415),
    ComanJoint("RShYaw", "RShr", "RShy", (0.0, 0.0, 1.0), -1.5708, 1.5708),
    ComanJoint("RElbj", "RShy", "RElb", (0.0, 1.0, 0.0), -2.3562, 0.0),
)
# Arms hanging, slightly abducted and forward, elbows bent [rad].
DEFAULT_ANGLES = {
    "WaistLat": 0.0,
    "WaistSag": 0.0,
    "WaistYaw": 0.0,
    "RShSag": -0.2,
    "RShLat": -0.17,
    "RShYaw": 0.0,
    "RElbj": -0.6,
    "LShSag": -0.2,
    "LShLat": 0.17,
    "LShYaw": 0.0,
    "LElbj": -0.6,
}


def _left(name: str) -> str:
    return "L" + name[1:] if name.startswith("R") else name


def _mirror_link(link: ComanLink) -> ComanLink:
    # Reflection y → -y: flips the y coordinates and the products of inertia with one y index.
    ox, oy, oz = link.origin
    cx, cy, cz = link.com
    ixx, iyy, izz, ixy, ixz, iyz = link.inertia
    return ComanLink(
        _left(link.name), (ox, -oy, oz), link.mass, (cx, -cy, cz), (ixx, iyy, izz, -ixy, ixz, -iyz)
    )


def _mirror_joint(joint: ComanJoint) -> ComanJoint:
    # A mirrored rotation about x or z turns the other way: those limits swap and change sign
    # (with the axis kept, as in the source file); rotations about y keep their limits.
    lower, upper = joint.lower, joint.upper
    if joint.axis[1] == 0.0:
        lower, upper = -upper, -lower
    return ComanJoint(
        _left(joint.name), _left(joint.parent), _left(joint.child), joint.axis, lower, upper
    )


LEFT_ARM_LINKS = tuple(_mirror_link(link) for link in RIGHT_ARM_LINKS)
LEFT_ARM_JOINTS = tuple(_mirror_joint(joint) for joint in RIGHT_ARM_JOINTS)
LINKS = (PELVIS, *WAIST_LINKS, *RIGHT_ARM_LINKS, *LEFT_ARM_LINKS)
JOINTS = (*WAIST_JOINTS, *RIGHT_ARM_JOINTS, *LEFT_ARM_JOINTS)


def _visuals(link: ComanLink) -> str:
    grey, red = (0.35, 0.35, 0.38, 1.0), (0.75, 0.15, 0.15, 1.0)
    if link.name == "base_link":
        return sdf.visual("pelvis", sdf.box((0.12, 0.2, 0.08)), xyz=(-0.02, 0, 0.03), rgba=grey)
    if link.name == "DWYTorso":
        return sdf.visual("torso", sdf.box((0.12, 0.2, 0.2)), xyz=(-0.03, 0, 0.12), rgba=red)
    if link.name.endswith("Shy"):
        return sdf.visual(link.name, sdf.capsule(0.035, 0.1), xyz=(0.008, 0, -0.07), rgba=grey)
    if link.name.endswith("Elb"):
        tip = np.asarray(FOREARM_TIP_IN_ELBOW)
        return sdf.visual(link.name, sdf.capsule(0.03, 0.14), xyz=0.5 * tip, rgba=grey)
    return sdf.visual(link.name, sdf.sphere(0.04), rgba=grey)


def coman_sdf(damping: float = 0.0) -> str:
    """SDFormat text of the 11-DOF upper body (``damping`` [N·m·s/rad] on every joint)."""
    elements = [
        sdf.link(
            link.name,
            sdf.inertial(link.mass, link.com, link.inertia) + _visuals(link),
            xyz=link.origin,
        )
        for link in LINKS
    ]
    elements += [
        sdf.revolute_joint(
            joint.name,
            joint.parent,
            joint.child,
            joint.axis,
            joint.lower,
            joint.upper,
            VELOCITY_LIMIT,
            EFFORT_LIMIT,
            damping=damping,
        )
        for joint in JOINTS
    ]
    com = RIGHT_ARM_LINKS[-1].com
    elements += [
        sdf.frame("ee", "RElb", FOREARM_TIP_IN_ELBOW),
        sdf.frame("l_ee", "LElb", FOREARM_TIP_IN_ELBOW),
        sdf.frame("r_forearm_com", "RElb", com),
    ]
    return sdf.model("coman", elements)


def add_coman_upper(
    plant: MultibodyPlant,
    *,
    X_WP: RigidTransform | None = None,
    damping: float = 0.0,
) -> ModelParts:
    """Adds the COMAN upper body (instance ``"coman"``) with its pelvis welded at ``X_WP``.

    Args:
        plant: an unfinalized plant.
        X_WP: pelvis pose in the world [m]; default 0.521 m above the origin.
        damping: viscous damping of every joint [N·m·s/rad], ≥ 0 (the source's Gazebo value: 3).

    Raises:
        ConfigError: negative or non-finite ``damping``.
    """
    if not (np.isfinite(damping) and damping >= 0):
        raise ConfigError(
            f"coman_upper: damping must be finite and >= 0 [N·m·s/rad], got {damping!r}",
            key="damping",
            value=damping,
        )
    (instance,) = Parser(plant).AddModelsFromString(coman_sdf(damping), "sdf")
    if X_WP is None:
        X_WP = RigidTransform([0.0, 0.0, PELVIS_HEIGHT])
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", instance), X_WP)
    # The position order of the finalized plant is Drake's; set defaults per joint instead.
    for name, angle in DEFAULT_ANGLES.items():
        plant.GetJointByName(name, instance).set_default_angle(angle)
    frames = {
        "ee": ("ee", instance),
        "l_ee": ("l_ee", instance),
        "r_forearm_com": ("r_forearm_com", instance),
        "torso": ("DWYTorso", instance),
        "pelvis": ("base_link", instance),
    }
    return ModelParts(instances={"coman": instance}, frame_names=frames, default_q=None)


# This module's models: the registry (primo.models.registry.MODEL_REGISTRY) declares their names.
MODELS = {
    "coman_upper": ModelEntry(
        add_coman_upper,
        "COMAN humanoid upper body (3 waist + 2x4 arm joints) on a fixed pelvis (thesis Sec. 3.3)",
    ),
}
