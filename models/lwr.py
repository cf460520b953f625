"""KUKA LWR IV+ (7 revolute joints, fixed base) and the serial-chain helpers of the LWR-like models.

Kinematics (published offsets, e.g. the standard DH table of the LWR IV+:
``d = (0.31, 0, 0.4, 0, 0.39, 0, 0.078) m``, ``alpha = (π/2, −π/2, −π/2, π/2, π/2, −π/2, 0)``,
``a = 0``): base→shoulder (A2) 0.31 m, shoulder→elbow (A4) 0.4 m, elbow→wrist (A6) 0.39 m,
wrist→flange 0.078 m. All link frames are parallel to the base frame at q = 0 (z up), each at
its joint; the joint axes in those frames are ``z, −y, z, y, z, −y, z`` — the directions of the DH
``z_{i−1}`` axes at q = 0, so the model reproduces the DH forward kinematics exactly (tested).
At q = 0 the arm stands upright and the flange is at height 1.178 m.

Dynamic parameters (per link i = 1..7, link frame at joint i as above):

- masses and CoM positions: the physically-consistent identification of a KUKA LWR 4+ by
  Bethge, Malzahn, Tsagarakis, Caldwell, "FloBaRoID — A software package for the identification
  of robot dynamics parameters", RAAD 2017 (Sec. 5, experiment with the 7-DoF Kuka LWR 4+), with
  the numbers as published by the authors in ``kjyv/FloBaRoID: model/kuka_lwr4_identified.urdf``
  (links ``lwr_1_link``..``lwr_7_link``, same joint-located, base-parallel link frames as here;
  that file places joints 2..5 at 0.2005/0.20 m spacings, i.e. 0.5 mm from the DH offsets used
  here — the CoMs are used unchanged relative to each joint). Link masses [kg]:
  2.6994, 2.7000, 2.5608, 2.6948, 2.8900, 0.3300, 0.4250 (sum 14.300 kg); the base link 2.0 kg
  with CoM 0.055 m above the mounting plane is that file's (non-identifiable) base value;
  total 16.30 kg, consistent with KUKA's 16 kg for the LWR 4+.
- rotational inertias: the identified inertia tensors in that file are not physically valid
  about the CoM (e.g. link 1: Iyy + Izz = 0.00403 < Ixx = 0.0191 kg·m², violating the triangle
  inequality), and the other complete published set found — Gaz, Flacco, De Luca, "Extracting
  feasible robot parameters from dynamic coefficients using nonlinear optimization methods",
  ICRA 2016, as transcribed in ``kjyv/FloBaRoID: model/kuka_lwr4_gaz.urdf`` — has tensors at
  the optimizer's bounds (e.g. link 7: Ixx = 0, Iyy = 3.2e-5 < Izz = 1.19e-4; link 1 not
  positive definite) and CoMs in an undocumented frame. The Jubien, Gautier, Janot (IFAC 2014)
  identification reports base (grouped) parameters only, which cannot be split into per-link
  masses/inertias. So each link's rotational inertia about its (published) CoM is **modeled** as
  the central inertia of a uniform solid cylinder of the link's mass along the link segment
  (radius ``LINK_RADIUS``, length = joint spacing; see :func:`link_inertia`), which satisfies
  Drake's validity checks by construction.
- joint limits (KUKA): ±170° for A1, A3, A5, A7 and ±120° for A2, A4, A6; max torques
  176, 176, 100, 100, 100, 38, 38 N·m; velocity limits 110, 110, 128, 128, 204, 184, 184 °/s
  (the LBR 4+ values in the same FloBaRoID file; the 112.5/180 °/s values found in several ROS
  URDFs, e.g. ``kuka-isir/rtt_lwr``, are lower, see ``LWR_VELOCITY_LIMITS_DEG``).

Collision geometry: one capsule per link segment (radius ``LINK_RADIUS``), a sphere at the
wrist, a "tool" on the flange for table contact (wiping) and optionally a fingertip sphere
(``lwr_hand``). The tool is a flat disc whose outer face is the ``ee`` plane
(``tool_shape="disc"``, the default; flush with the flange face) or a ball centered at the
``ee`` origin (``tool_shape="ball"``) whose outermost point, the frame ``tool_tip`` at
``TOOL_BALL_RADIUS`` along z_ee, is the single contact point on a table: a flat face on a flat
table has no unique deepest point in Drake's point contact (the contact point jumps along the
rim), and the ball also keeps the flange face ``TOOL_BALL_RADIUS`` above the table. The
``tool_tip`` frame (the disc: at ``ee``) is a named task frame of ``lwr``. Collisions between
the links of one arm are filtered (the real arm's self-collision is not modeled).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from primo.models import sdf
from primo.models.registry import ModelEntry, ModelParts
from primo.systems.core.errors import ModelError, UnknownNameError

# Published kinematic offsets [m]: base→shoulder (A2), shoulder→elbow (A4), elbow→wrist (A6),
# wrist→flange.
D_BASE_SHOULDER = 0.31
D_SHOULDER_ELBOW = 0.4
D_ELBOW_WRIST = 0.39
D_WRIST_FLANGE = 0.078
# Height of the joint-1 housing above the mounting plane [m] (FloBaRoID file: base link 0.11 m);
# it does not change the kinematics (A1 is vertical through the base).
BASE_HEIGHT = 0.11
LINK_RADIUS = 0.07  # [m] link tube radius for the collision capsules and the modeled inertia
FLANGE_RADIUS = 0.04  # [m]

LWR_JOINT_LIMITS_DEG = (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0)  # [deg] ±
LWR_VELOCITY_LIMITS_DEG = (110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0)  # [deg/s]
LWR_EFFORT_LIMITS = (176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0)  # [N·m]
LWR_DEFAULT_Q = (0.0, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0)  # [rad] non-singular home posture


@dataclass(frozen=True)
class ChainLink:
    """One moving link of an upright serial chain and the revolute joint that drives it.

    The link frame is at the joint, parallel to the base frame at q = 0; the chain is stacked
    along +z: the next link's frame is ``length`` above this one.

    Attributes:
        name: link (body) name; the joint is called ``<name>_joint``.
        axis: joint axis in the link frame (unit vector).
        length: distance to the next joint along z [m] (collision capsule and inertia length).
        mass: [kg].
        com: CoM in the link frame [m].
        limit: position limit ± [rad].
        velocity: velocity limit [rad/s].
        effort: effort limit [N·m] (> 0 adds an actuator).
        radius: collision/inertia radius [m].
        wrist: True for the wrist pitch link (collision sphere at the joint).
    """

    name: str
    axis: tuple[float, float, float]
    length: float
    mass: float
    com: tuple[float, float, float]
    limit: float
    velocity: float
    effort: float
    radius: float = LINK_RADIUS
    wrist: bool = False


def _deg(x: float) -> float:
    return math.radians(x)


# Bethge et al. 2017 identified masses [kg] and CoMs [m] (see module docstring), per LWR link.
_LWR_MASS_COM = (
    (2.699398430266321, (2.1576363099272154e-18, -0.05791378111041527, 0.1300436772722218)),
    (2.7000226191417034, (0.03389294823306512, 0.0554914748530748, 0.12214399557769494)),
    (2.5607528320164046, (0.008837162643552937, -0.03883527107958287, 0.036838071570309994)),
    (2.694828511682384, (-0.00015020337569412982, 0.015542528987472085, 0.1914996341257552)),
    (2.889996528598428, (0.0040759675024799056, 0.01379326692163828, 0.0027056887502749623)),
    (0.3300010816488189, (-0.03209745280088879, -0.012943742050173478, -0.002541483544013377)),
    (0.42499897713078827, (-0.011348016660354789, 0.039861036904852765, -0.030997612472571563)),
)
BASE_MASS = 2.0  # [kg] FloBaRoID file's base link (welded; does not enter the arm dynamics)
BASE_COM = (0.0, 0.0, 0.055)  # [m]

_LWR_AXES = ((0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1))
# Joint spacings along the upright arm [m]: A1 (0.11) -> A2 (0.31) -> A3 -> A4 (0.71) -> A5 ->
# A6 (1.10) -> A7 at the flange (1.178). A1/A3/A5/A7 lie on vertical axes through the chain, so
# where they sit along z does not change the kinematics; A3 and A5 are put mid-segment (as on the
# robot) and A7 at the flange (as in the FloBaRoID file, whose link-7 CoM is given there).
_LWR_LENGTHS = (
    D_BASE_SHOULDER - BASE_HEIGHT,
    D_SHOULDER_ELBOW / 2,
    D_SHOULDER_ELBOW / 2,
    D_ELBOW_WRIST - 0.19,
    0.19,
    D_WRIST_FLANGE,
    0.0,
)

LWR_LINKS: tuple[ChainLink, ...] = tuple(
    ChainLink(
        name=f"link{i + 1}",
        axis=_LWR_AXES[i],
        length=_LWR_LENGTHS[i],
        mass=_LWR_MASS_COM[i][0],
        com=_LWR_MASS_COM[i][1],
        limit=_deg(LWR_JOINT_LIMITS_DEG[i]),
        velocity=_deg(LWR_VELOCITY_LIMITS_DEG[i]),
        effort=LWR_EFFORT_LIMITS[i],
        radius=FLANGE_RADIUS if i == 6 else LINK_RADIUS,
        wrist=(i == 5),
    )
    for i in range(7)
)
LWR_LINK_MASS_TOTAL = sum(link.mass for link in LWR_LINKS)  # [kg] moving links only

# Length of the flange body used for its modeled inertia (the flange sits below the ee plane).
_FLANGE_BODY_LENGTH = 2 * abs(_LWR_MASS_COM[6][1][2])


@dataclass(frozen=True)
class Fingertip:
    """A fingertip sphere welded to the flange (``lwr_hand``).

    The thesis' end-effectors are triangular metal plates with three rubber feet (Sec. 5.4.1); a
    single rubber-coated sphere with one contact point is used instead.

    Attributes:
        radius: sphere radius [m]; its center is ``radius`` beyond the flange (touching it).
        mass: [kg].
        mu: Coulomb friction coefficient (static = dynamic).
    """

    radius: float = 0.025
    # Solid aluminium sphere (2700 kg/m³) of that radius; the plate's mass is not published.
    mass: float = 2700.0 * 4.0 / 3.0 * math.pi * 0.025**3
    mu: float = 1.0


TOOL_RADIUS = 0.04  # [m] flat tool disc on the flange (its outer face is the ee plane)
TOOL_THICKNESS = 0.01  # [m]
TOOL_MU = 0.5  # Coulomb friction of the tool pad (a modeling choice; not in the thesis)
TOOL_MASS = 1e-3  # [kg] nominal (the thesis' wiping tool mass is not given)
TOOL_BALL_RADIUS = 0.02  # [m] ball tool: center at ee, its tip TOOL_BALL_RADIUS along z_ee
TOOL_SHAPES = ("disc", "ball")


def tool_tip_offset(tool_shape: str) -> float:
    """Distance [m] of the ``tool_tip`` frame (the tool's contact point) from ee along z_ee."""
    if tool_shape not in TOOL_SHAPES:
        raise UnknownNameError("LWR tool shape", tool_shape, TOOL_SHAPES)
    return TOOL_BALL_RADIUS if tool_shape == "ball" else 0.0


def link_inertia(link: ChainLink) -> tuple[float, float, float]:
    """Modeled central inertia (ixx, iyy, izz) [kg·m²] of ``link`` (module docstring).

    A uniform solid cylinder of the link's mass, radius ``link.radius`` and length
    ``link.length`` along z: ``ixx = iyy = m (3 r² + L²) / 12``, ``izz = m r² / 2``; the wrist
    (zero length, a ball-shaped housing) is a solid sphere ``2 m r² / 5``; the flange (length 0
    in the chain) uses the flange body length below the ee plane.
    """
    if link.wrist and link.length <= 0:
        return sdf.solid_sphere_inertia(link.mass, link.radius)
    length = link.length if link.length > 0 else _FLANGE_BODY_LENGTH
    return sdf.solid_cylinder_inertia(link.mass, link.radius, length)


def _link_geometry(link: ChainLink, color) -> str:
    """Collision capsule/sphere + visual along the segment of ``link``."""
    r, length = link.radius, link.length
    if length <= 0:
        # Flange: a short cylinder just below the ee plane.
        geom = sdf.cylinder(r, _FLANGE_BODY_LENGTH)
        xyz = (0, 0, -_FLANGE_BODY_LENGTH / 2)
        return sdf.collision(f"{link.name}_collision", geom, xyz) + sdf.visual(
            f"{link.name}_visual", geom, xyz, rgba=color
        )
    body = ""
    if link.wrist:
        body += sdf.collision(f"{link.name}_ball", sdf.sphere(r)) + sdf.visual(
            f"{link.name}_ball_visual", sdf.sphere(r), rgba=color
        )
        # A cylinder (not a capsule) so that nothing sticks out beyond the flange plane.
        geom = sdf.cylinder(FLANGE_RADIUS, length)
    else:
        geom = sdf.capsule(r, length)
    xyz = (0, 0, length / 2)
    return (
        body
        + sdf.collision(f"{link.name}_collision", geom, xyz)
        + sdf.visual(f"{link.name}_visual", geom, xyz, rgba=color)
    )


def chain_elements(links: Sequence[ChainLink], *, base_height: float = BASE_HEIGHT) -> list[str]:
    """SDFormat elements (links + joints) of an upright chain on a base link ``link0``.

    ``link0`` (the base, ``base_height`` tall) has its frame on the mounting plane; link k's
    frame is at height ``base_height + sum(length of links before k)`` at q = 0.
    """
    orange, grey = (1.0, 0.49, 0.0, 1.0), (0.6, 0.6, 0.6, 1.0)
    base_geometry, base_center = sdf.cylinder(LINK_RADIUS, base_height), (0, 0, base_height / 2)
    base = sdf.link(
        "link0",
        sdf.inertial(
            BASE_MASS, BASE_COM, sdf.solid_cylinder_inertia(BASE_MASS, LINK_RADIUS, base_height)
        )
        + sdf.collision("link0_collision", base_geometry, base_center)
        + sdf.visual("link0_visual", base_geometry, base_center, rgba=grey),
    )
    elements = [base]
    z = base_height
    parent = "link0"
    for k, link in enumerate(links):
        color = orange if k % 2 == 0 else grey
        body = sdf.inertial(link.mass, link.com, link_inertia(link)) + _link_geometry(link, color)
        elements.append(sdf.link(link.name, body, xyz=(0, 0, z)))
        elements.append(
            sdf.revolute_joint(
                f"{link.name}_joint",
                parent,
                link.name,
                link.axis,
                -link.limit,
                link.limit,
                link.velocity,
                link.effort,
            )
        )
        parent = link.name
        z += link.length
    return elements


def self_collision_filter(names: Sequence[str]) -> str:
    """A Drake collision filter group that excludes collisions among the bodies ``names``."""
    members = "".join(f"<drake:member>{n}</drake:member>" for n in names)
    return (
        f'<drake:collision_filter_group name="self">{members}'
        "<drake:ignored_collision_filter_group>self</drake:ignored_collision_filter_group>"
        "</drake:collision_filter_group>"
    )


def add_chain(
    plant: MultibodyPlant,
    name: str,
    links: Sequence[ChainLink],
    X_WBase: RigidTransform | None = None,
    *,
    tool: bool = True,
    tool_shape: str = "disc",
    fingertip: Fingertip | None = None,
    extra_elements: Sequence[str] = (),
) -> ModelInstanceIndex:
    """Adds an upright chain of ``links`` as model instance ``name``, base welded at ``X_WBase``.

    The last link's frame is the flange; an ``ee`` frame is put there (z out of the flange).

    Args:
        plant: an unfinalized plant.
        name: model instance name (also the prefix that keeps several arms apart).
        links: the moving links, base to flange.
        X_WBase: pose of the base (mounting plane) in world; identity if None.
        tool: add the tool at the flange (wiping contact).
        tool_shape: ``"disc"`` (flat disc, outer face at the ee plane) or ``"ball"`` (sphere of
            radius ``TOOL_BALL_RADIUS`` centered at ee). Either adds the frame ``tool_tip`` at
            the tool's outermost point on the z_ee axis (:func:`tool_tip_offset`).
        fingertip: add a ``fingertip`` body (sphere, center at ee + radius·z) welded to the flange.
        extra_elements: more SDFormat elements (e.g. ``<frame>``s) for the model.

    Raises:
        ModelError: the plant is finalized or ``name`` is already a model instance.
        UnknownNameError: an unknown ``tool_shape``.
    """
    if tool_shape not in TOOL_SHAPES:
        raise UnknownNameError("LWR tool shape", tool_shape, TOOL_SHAPES)
    if plant.is_finalized():
        raise ModelError(f"cannot add chain {name!r}: the plant is already finalized")
    if plant.HasModelInstanceNamed(name):
        raise ModelError(f"cannot add chain {name!r}: a model instance with that name exists")
    flange = links[-1].name
    elements = chain_elements(links)
    elements.append(sdf.frame("ee", flange))
    body_names = ["link0"] + [link.name for link in links]
    if tool:
        # A separate tool body welded to the flange, its frame at the geometry's center.
        if tool_shape == "disc":
            tool_geometry = sdf.cylinder(TOOL_RADIUS, TOOL_THICKNESS)
            tool_inertia = sdf.solid_cylinder_inertia(TOOL_MASS, TOOL_RADIUS, TOOL_THICKNESS)
            center = -TOOL_THICKNESS / 2  # [m] along z_ee
        else:
            tool_geometry = sdf.sphere(TOOL_BALL_RADIUS)
            tool_inertia = sdf.solid_sphere_inertia(TOOL_MASS, TOOL_BALL_RADIUS)
            center = 0.0
        tool_link = sdf.link(
            "tool",
            sdf.inertial(TOOL_MASS, (0, 0, 0), tool_inertia)
            + sdf.collision("tool_collision", tool_geometry, mu_static=TOOL_MU)
            + sdf.visual("tool_visual", tool_geometry, rgba=(0.2, 0.2, 0.2, 1)),
            xyz=(0, 0, center),
            relative_to="ee",
        )
        elements += [tool_link, sdf.fixed_joint("tool_weld", flange, "tool")]
        elements.append(sdf.frame("tool_tip", flange, xyz=(0, 0, tool_tip_offset(tool_shape))))
        body_names.append("tool")
    if fingertip is not None:
        tip_geometry = sdf.sphere(fingertip.radius)
        tip = sdf.link(
            "fingertip",
            sdf.inertial(
                fingertip.mass,
                (0, 0, 0),
                sdf.solid_sphere_inertia(fingertip.mass, fingertip.radius),
            )
            + sdf.collision("fingertip_collision", tip_geometry, mu_static=fingertip.mu)
            + sdf.visual("fingertip_visual", tip_geometry, rgba=(0.1, 0.1, 0.1, 1)),
            xyz=(0, 0, fingertip.radius),
            relative_to="ee",
        )
        elements += [tip, sdf.fixed_joint("fingertip_weld", flange, "fingertip")]
        body_names.append("fingertip")
    elements.append(self_collision_filter(body_names))
    elements += list(extra_elements)
    (instance,) = Parser(plant).AddModelsFromString(sdf.model(name, elements), "sdf")
    plant.WeldFrames(
        plant.world_frame(),
        plant.GetFrameByName("link0", instance),
        X_WBase if X_WBase is not None else RigidTransform(),
    )
    return instance


def set_default_joint_angles(
    plant: MultibodyPlant,
    instance: ModelInstanceIndex,
    links: Sequence[ChainLink],
    q: Sequence[float],
) -> None:
    """Sets the default angles [rad] of the chain's joints (base to flange)."""
    if len(q) != len(links):
        raise ModelError(f"default q has {len(q)} entries, the chain has {len(links)} joints")
    for link, angle in zip(links, q):
        plant.GetJointByName(f"{link.name}_joint", instance).set_default_angle(float(angle))


def add_lwr_arm(
    plant: MultibodyPlant,
    name: str = "lwr",
    X_WBase: RigidTransform | None = None,
    *,
    fingertip: Fingertip | None = None,
    tool: bool | None = None,
    tool_shape: str = "disc",
    default_q: Sequence[float] = LWR_DEFAULT_Q,
) -> ModelInstanceIndex:
    """Adds one KUKA LWR IV+ as model instance ``name`` with its base welded at ``X_WBase``.

    Frames (in the instance): ``ee`` (flange, z out of the flange), ``elbow`` (at A4),
    ``shoulder`` (at A2); bodies ``link0`` (base) .. ``link7`` (flange), optionally ``tool`` and
    ``fingertip``.

    Args:
        plant: an unfinalized plant.
        name: model instance name (unique per arm).
        X_WBase: base pose in world (identity if None).
        fingertip: a fingertip sphere at the flange (see :class:`Fingertip`).
        tool: the tool at the flange; default: only when there is no fingertip.
        tool_shape: ``"disc"`` or ``"ball"`` (see :func:`add_chain`).
        default_q: default joint angles [rad] (7).
    """
    extra = [sdf.frame("shoulder", "link2"), sdf.frame("elbow", "link4")]
    instance = add_chain(
        plant,
        name,
        LWR_LINKS,
        X_WBase,
        tool=(fingertip is None) if tool is None else tool,
        tool_shape=tool_shape,
        fingertip=fingertip,
        extra_elements=extra,
    )
    set_default_joint_angles(plant, instance, LWR_LINKS, default_q)
    return instance


def dh_forward_kinematics(q: Sequence[float]) -> np.ndarray:
    """X_BaseFlange (4×4) from the standard DH table of the LWR IV+ (independent of Drake).

    ``T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` with ``d = (0.31, 0, 0.4, 0, 0.39, 0, 0.078)``,
    ``a = 0``, ``alpha = (π/2, −π/2, −π/2, π/2, π/2, −π/2, 0)``.
    """
    d = (D_BASE_SHOULDER, 0.0, D_SHOULDER_ELBOW, 0.0, D_ELBOW_WRIST, 0.0, D_WRIST_FLANGE)
    alpha = (np.pi / 2, -np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, 0.0)
    T = np.eye(4)
    for qi, di, ai in zip(q, d, alpha):
        c, s, ca, sa = np.cos(qi), np.sin(qi), np.cos(ai), np.sin(ai)
        T = T @ np.array(
            [[c, -s * ca, s * sa, 0.0], [s, c * ca, -c * sa, 0.0], [0.0, sa, ca, di], [0, 0, 0, 1]]
        )
    return T


def add_lwr(
    plant: MultibodyPlant,
    *,
    tool: bool = True,
    tool_shape: str = "disc",
    instance_name: str = "lwr",
    X_WB: RigidTransform | None = None,
) -> ModelParts:
    """Registry add function of ``lwr``: one LWR IV+ (instance ``lwr`` at the world origin).

    Options: ``tool`` (add the flange tool), ``tool_shape`` ``"disc"`` or ``"ball"``
    (:func:`add_chain`); ``instance_name`` and base pose ``X_WB`` (identity if None) to put
    several arms side by side in one plant (the interference scenarios' runs).
    """
    instance = add_lwr_arm(plant, instance_name, X_WB, tool=tool, tool_shape=tool_shape)
    names = ("ee", "elbow", "shoulder", "tool_tip") if tool else ("ee", "elbow", "shoulder")
    return ModelParts(
        instances={instance_name: instance},
        frame_names={k: (k, instance) for k in names},
        default_q=None,  # the joints' default angles (LWR_DEFAULT_Q)
        description="KUKA LWR IV+, 7 DoF, fixed base (published kinematics + identified masses)",
    )


# This module's models: the registry (primo.models.registry.MODEL_REGISTRY) declares their names.
MODELS = {
    "lwr": ModelEntry(add_lwr, "KUKA LWR IV+, 7 DoF, fixed base, flange tool for table contact"),
}


def with_names(links: Sequence[ChainLink], names: Sequence[str]) -> tuple[ChainLink, ...]:
    """Copies of ``links`` renamed to ``names`` (for chains built from LWR link modules)."""
    return tuple(replace(link, name=n) for link, n in zip(links, names, strict=True))
