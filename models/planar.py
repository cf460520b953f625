"""Planar serial arms with revolute joints: ``planar2``, ``planar3`` and ``planar4``.

All three are made by one generator, :func:`add_planar_chain`, from a :class:`PlanarChain`
description (link lengths, masses, CoM positions, plane, limits). The link frames of a chain
all have the model frame's orientation at q = 0; link ``i`` (1-based, ``link{i}``) has its
origin on joint ``i``, which rotates about the fixed ``axis`` (normal of the plane). At q = 0
the links point along ``direction``; joint angles are *relative* (joint ``i`` rotates link ``i``
with respect to link ``i-1``), so the absolute angle of link ``i`` is ``q_1 + ... + q_i``.
Gravity is Drake's default, ``g_W = (0, 0, -9.81)`` [m/s²].

The welded ``base`` link is massless; the chain's mass is the sum of the link masses.
Only visual geometry is added (no collision geometry): the thesis' planar experiments have no
self-collision, and overlapping links must not generate contact forces.

Models:

- ``planar2`` (thesis Sec. 4.2, the projection-shaping illustration): two unit links
  (1 m) in the horizontal x-y plane, joint axes +z, q = 0 along +x. The tip is
  ``p = (c1 + c12, s1 + s12, 0)``, so at q = (π/12, π/3) the tip Jacobian is
  Jx = (-1.22, -0.97), Jy = (1.22, 0.26) as printed in Sec. 4.2. Sec. 4.2 is purely
  kinematic; putting the arm in the horizontal plane keeps Drake's default gravity
  perpendicular to the plane, so gravity does no work and the gravity torques are zero.
  Masses (our choice, not in the thesis): each link a uniform 1 kg thin cylinder
  (radius 0.01 m) with its CoM at the midpoint. Limits (our choice): ±π [rad],
  2 [rad/s] (as planar3), 20 [N·m].
- ``planar3`` (thesis Sec. 3.2): D = 3 links in the vertical y-z plane under gravity, joint
  axes +x, q = 0 stretched horizontally along +y (so link ``i`` makes the absolute angle
  q_1 + ... + q_i with +y, counter-clockwise towards +z). Total mass 1 kg and length 1 m:
  each link 1/3 kg, 1/3 m, CoM at the midpoint. A uniform rod has a degenerate inertia
  (zero about its axis), which fails Drake's inertia validity check, so each link is a thin
  solid cylinder of radius 0.01 m (about-axis inertia m r²/2 ≈ 1.7e-5 kg·m²). Limits as in
  Sec. 3.2: joint 1 continuous (no position limit, "can oscillate around 360 degrees"),
  joints 2 and 3 ±π [rad]; all velocity limits 2 [rad/s]. Effort limits are not given in the
  thesis; we use 20 [N·m] (the worst-case gravity torque at joint 1 is
  m g l / 2 = 4.9 N·m, so PD-like objectives have 4x headroom).
- ``planar4`` (thesis Sec. 4.4.3, Fig. 4.7): 4 links of 0.5 m in the vertical y-z plane under
  gravity, joint axes +x, each link a 3 kg point mass at its midpoint (total 12 kg, 2 m).
  A point mass has zero rotational inertia, which Drake rejects; each mass is a solid sphere
  of radius 0.01 m (I = 2/5 m r² = 1.2e-4 kg·m²), negligible next to the chain's inertia
  about the joints (≥ 3·0.25² = 0.19 kg·m²). Zero configuration: the arm points straight up
  (+z), positive angles rotate towards -y (right-hand rule about +x), so the absolute angle
  φ_i = q_1 + ... + q_i gives link direction (y, z) = (-sin φ_i, cos φ_i). With this
  convention the thesis' q0 = (1.15, 0.85, 0.5, 0.6) rad is an arm bent over to the -y side,
  with the end of link 2 at (-0.91, -0.004) m near target B (-0.8, 0) and the tip at
  (-1.23, -0.90) m below target A (-1.6, 0); both targets (on the -y side, at the height of
  the base) are reachable. Frames ``tip`` (end of link 4, task A) and ``link2_end``
  (end of link 2, task B). Limits: the thesis (Sec. 4.4.4) says GHC with α_AB = 1 "violates
  hard joint limits" but gives no values; we use ±π [rad] for every joint (the widest range
  that keeps relative angles unique, as in planar3), overridable with the
  ``position_limit`` option. Velocity limit 10 [rad/s] and effort limit 1000 [N·m] are our
  choice (not in the thesis); the effort limit is overridable with the ``effort_limit``
  option. Note that the PD tasks of Sec. 4.4.3 (K = 200 1/s² on errors of ~1 m, scaled by the
  task inertia) command ~1500 N·m in the first instants from q0, which a 1000 N·m limit clamps
  in a discrete plant; the ``planar4_ghc`` scenario therefore raises the limit. The
  ``link_masses`` option [kg] replaces the four 3 kg masses (a controller's model with a
  mass error, ``planar4_ghc``'s ``controller_mass_error``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from primo.models import sdf
from primo.models.registry import ModelEntry, ModelParts
from primo.systems.core.errors import ConfigError, ModelError

_LINK_COLORS = ((0.85, 0.45, 0.1, 1.0), (0.2, 0.45, 0.8, 1.0))


@dataclass(frozen=True)
class PlanarChain:
    """Description of a planar revolute chain (see the module docstring for conventions).

    Attributes:
        name: model (and default instance) name.
        lengths: link lengths [m].
        masses: link masses [kg].
        com_fractions: CoM position along each link as a fraction of its length.
        body: ``"rod"`` (solid cylinder of ``radius`` along the link) or ``"point"``
            (solid sphere of ``radius`` at the CoM) — the inertia model of each link.
        radius: cylinder or sphere radius [m].
        axis: joint axis (plane normal) in the model frame.
        direction: unit direction of every link at q = 0 in the model frame (⊥ ``axis``).
        position_limits: per joint ``(lower, upper)`` [rad], or ``None`` for a continuous joint.
        velocity_limit: per-joint velocity limit [rad/s].
        effort_limit: per-joint effort limit [N·m] (> 0, so every joint is actuated).
        frames: task frame name → (1-based link index, fraction of that link's length).
        default_q: nominal configuration [rad].
        description: one line for ``primo list``.
    """

    name: str
    lengths: tuple[float, ...]
    masses: tuple[float, ...]
    com_fractions: tuple[float, ...]
    body: str
    radius: float
    axis: tuple[float, float, float]
    direction: tuple[float, float, float]
    position_limits: tuple[tuple[float, float] | None, ...]
    velocity_limit: float
    effort_limit: float
    frames: dict[str, tuple[int, float]] = field(default_factory=dict)
    default_q: tuple[float, ...] = ()
    description: str = ""


def _rpy_z_to(direction: np.ndarray) -> tuple[float, float, float]:
    # SDFormat rpy is R = Rz(yaw) Ry(pitch) Rx(roll); with yaw = 0,
    # R ẑ = (cos r sin p, -sin r, cos r cos p), which we solve for the link direction.
    dx, dy, dz = direction
    return (-float(np.arcsin(np.clip(dy, -1.0, 1.0))), float(np.arctan2(dx, dz)), 0.0)


def link_inertia(chain: PlanarChain, i: int) -> np.ndarray:
    """Rotational inertia of link ``i`` (0-based) about its CoM in the link frame [kg·m²]."""
    m, r, d = chain.masses[i], chain.radius, np.asarray(chain.direction, dtype=float)
    if chain.body == "point":
        return np.diag(sdf.solid_sphere_inertia(m, r))
    side, _, along = sdf.solid_cylinder_inertia(m, r, chain.lengths[i])
    return side * (np.eye(3) - np.outer(d, d)) + along * np.outer(d, d)


def chain_sdf(chain: PlanarChain) -> str:
    """SDFormat text of ``chain`` (a massless ``base`` link and ``link1`` ... ``linkN``)."""
    n = len(chain.lengths)
    sizes = {len(chain.masses), len(chain.com_fractions), len(chain.position_limits)}
    if sizes != {n} or n == 0 or len(chain.default_q) not in (0, n):
        raise ModelError(f"planar chain {chain.name!r}: inconsistent per-link data sizes")
    if chain.body not in ("rod", "point"):
        raise ModelError(f"planar chain {chain.name!r}: unknown body model {chain.body!r}")
    axis = np.asarray(chain.axis, dtype=float)
    d = np.asarray(chain.direction, dtype=float)
    if abs(np.linalg.norm(d) - 1) > 1e-12 or abs(axis @ d) > 1e-12:
        raise ModelError(f"planar chain {chain.name!r}: direction must be a unit vector ⊥ axis")
    rpy = _rpy_z_to(d)
    elements = [sdf.link("base", sdf.inertial(0.0) + sdf.visual("base_visual", sdf.sphere(0.04)))]
    parent = "base"
    for i in range(n):
        name, length = f"link{i + 1}", chain.lengths[i]
        com = chain.com_fractions[i] * length * d
        inertia = link_inertia(chain, i)
        body = sdf.inertial(
            chain.masses[i],
            com,
            (*np.diag(inertia), inertia[0, 1], inertia[0, 2], inertia[1, 2]),
        )
        body += sdf.visual(
            f"{name}_visual",
            sdf.cylinder(0.02, length),
            xyz=0.5 * length * d,
            rpy=rpy,
            rgba=_LINK_COLORS[i % 2],
        )
        if chain.body == "point":
            body += sdf.visual(f"{name}_mass", sdf.sphere(0.05), xyz=com, rgba=(0.1, 0.1, 0.1, 1))
        offset = (0.0, 0.0, 0.0) if i == 0 else chain.lengths[i - 1] * d
        elements.append(sdf.link(name, body, xyz=offset, relative_to=parent))
        limits = chain.position_limits[i]
        lower, upper = (None, None) if limits is None else limits
        elements.append(
            sdf.revolute_joint(
                f"joint{i + 1}",
                parent,
                name,
                axis,
                lower,
                upper,
                chain.velocity_limit,
                chain.effort_limit,
            )
        )
        parent = name
    for frame_name, (link_index, fraction) in chain.frames.items():
        offset = fraction * chain.lengths[link_index - 1] * d
        elements.append(sdf.frame(frame_name, f"link{link_index}", offset))
    return sdf.model(chain.name, elements)


def add_planar_chain(
    plant: MultibodyPlant,
    chain: PlanarChain,
    *,
    instance_name: str | None = None,
    X_WB: RigidTransform | None = None,
) -> ModelParts:
    """Adds ``chain`` to ``plant``, welding its ``base`` at ``X_WB`` (identity by default).

    Args:
        plant: an unfinalized plant.
        chain: the chain description.
        instance_name: model instance name (default ``chain.name``).
        X_WB: pose of the base frame B in the world W.
    """
    text = chain_sdf(chain)
    name = instance_name or chain.name
    if name != chain.name:
        text = text.replace(f'<model name="{chain.name}">', f'<model name="{name}">', 1)
    (instance,) = Parser(plant).AddModelsFromString(text, "sdf")
    plant.WeldFrames(
        plant.world_frame(), plant.GetFrameByName("base", instance), X_WB or RigidTransform()
    )
    frames = {key: (key, instance) for key in chain.frames}
    for i in range(len(chain.lengths)):
        frames[f"link{i + 1}"] = (f"link{i + 1}", instance)
    return ModelParts(
        instances={name: instance},
        frame_names=frames,
        default_q=np.array(chain.default_q, dtype=float) if chain.default_q else None,
        description=chain.description,
    )


PLANAR2 = PlanarChain(
    name="planar2",
    lengths=(1.0, 1.0),
    masses=(1.0, 1.0),
    com_fractions=(0.5, 0.5),
    body="rod",
    radius=0.01,
    axis=(0.0, 0.0, 1.0),
    direction=(1.0, 0.0, 0.0),
    position_limits=((-np.pi, np.pi), (-np.pi, np.pi)),
    velocity_limit=2.0,  # [rad/s]
    effort_limit=20.0,  # [N·m]
    frames={"tip": (2, 1.0)},
    default_q=(np.pi / 12, np.pi / 3),
    description="2-DOF unit-link arm in the horizontal x-y plane (thesis Sec. 4.2)",
)

PLANAR3 = PlanarChain(
    name="planar3",
    lengths=(1 / 3, 1 / 3, 1 / 3),
    masses=(1 / 3, 1 / 3, 1 / 3),
    com_fractions=(0.5, 0.5, 0.5),
    body="rod",
    radius=0.01,
    axis=(1.0, 0.0, 0.0),
    direction=(0.0, 1.0, 0.0),
    position_limits=(None, (-np.pi, np.pi), (-np.pi, np.pi)),
    velocity_limit=2.0,  # [rad/s], thesis Sec. 3.2
    effort_limit=20.0,  # [N·m], our choice
    frames={"tip": (3, 1.0)},
    default_q=(-np.pi / 4, np.pi / 3, np.pi / 3),
    description="3-DOF 1 kg / 1 m arm in the vertical y-z plane (thesis Sec. 3.2)",
)

_PLANAR4_LINK = 0.5  # [m]


PLANAR4_EFFORT_LIMIT = 1000.0  # [N·m], our choice (see the module docstring)
PLANAR4_LINK_MASS = 3.0  # each link's point mass (thesis sec. 4.4.3) [kg]


def planar4_chain(
    position_limit: float = np.pi,
    effort_limit: float = PLANAR4_EFFORT_LIMIT,
    link_masses: tuple[float, ...] | None = None,
) -> PlanarChain:
    """The planar4 description with joint limits ±``position_limit`` [rad], ``effort_limit`` [N·m].

    ``link_masses`` [kg] (4 values; default :data:`PLANAR4_LINK_MASS` each) replaces the point
    masses, e.g. for a controller's model with a mass error; each sphere's inertia 2/5 m r²
    scales with its mass.

    Raises:
        ConfigError: a limit or a mass that is not positive and finite, or not 4 masses.
    """
    if not (np.isfinite(position_limit) and position_limit > 0):
        raise ConfigError(
            f"planar4: position_limit must be a positive finite angle [rad], "
            f"got {position_limit!r}",
            key="position_limit",
            value=position_limit,
        )
    if not (np.isfinite(effort_limit) and effort_limit > 0):
        raise ConfigError(
            f"planar4: effort_limit must be a positive finite torque [N·m], got {effort_limit!r}",
            key="effort_limit",
            value=effort_limit,
        )
    masses = (PLANAR4_LINK_MASS,) * 4 if link_masses is None else tuple(map(float, link_masses))
    if len(masses) != 4 or not all(np.isfinite(m) and m > 0 for m in masses):
        raise ConfigError(
            f"planar4: link_masses must be 4 positive finite masses [kg], got {link_masses!r}",
            key="link_masses",
            value=link_masses,
        )
    return PlanarChain(
        name="planar4",
        lengths=(_PLANAR4_LINK,) * 4,
        masses=masses,
        com_fractions=(0.5,) * 4,
        body="point",
        radius=0.01,
        axis=(1.0, 0.0, 0.0),
        direction=(0.0, 0.0, 1.0),
        position_limits=((-position_limit, position_limit),) * 4,
        velocity_limit=10.0,  # [rad/s], our choice
        effort_limit=float(effort_limit),  # [N·m]
        frames={"tip": (4, 1.0), "link2_end": (2, 1.0)},
        default_q=(1.15, 0.85, 0.5, 0.6),  # thesis Sec. 4.4.3 [rad]
        description="4-DOF 12 kg / 2 m point-mass arm in the vertical y-z plane (Sec. 4.4.3)",
    )


def add_planar2(plant: MultibodyPlant, **options) -> ModelParts:
    """Adds ``planar2`` (options: ``instance_name``, ``X_WB``)."""
    return add_planar_chain(plant, PLANAR2, **options)


def add_planar3(plant: MultibodyPlant, **options) -> ModelParts:
    """Adds ``planar3`` (options: ``instance_name``, ``X_WB``)."""
    return add_planar_chain(plant, PLANAR3, **options)


def add_planar4(
    plant: MultibodyPlant,
    *,
    position_limit: float = np.pi,
    effort_limit: float = PLANAR4_EFFORT_LIMIT,
    link_masses: tuple[float, ...] | None = None,
    **options,
) -> ModelParts:
    """Adds ``planar4`` with joint limits ±``position_limit`` [rad] and ±``effort_limit`` [N·m].

    Discrete (SAP) plants clamp the actuation to the effort limit; ``link_masses`` [kg] as in
    planar4_chain; see add_planar_chain for the other options.
    """
    chain = planar4_chain(position_limit, effort_limit, link_masses)
    return add_planar_chain(plant, chain, **options)


# This module's models: the registry (primo.models.registry.MODEL_REGISTRY) declares their names.
MODELS = {
    "planar2": ModelEntry(add_planar2, PLANAR2.description),
    "planar3": ModelEntry(add_planar3, PLANAR3.description),
    "planar4": ModelEntry(add_planar4, planar4_chain().description),
}
