"""URDF text of the ``lwr`` model (KUKA LWR IV+) from the numbers of :mod:`primo.models.lwr`.

Peer libraries built on pinocchio (TSID, pink) read URDF, not Drake's SDFormat; this module
writes the same robot for them so that a comparison runs both controllers on one model
(``primo.analysis.bench.peers``). Every number comes from :mod:`primo.models.lwr` (which cites its
sources): the published DH offsets of the LWR IV+ for the kinematics, the link masses and CoMs
of the physically consistent identification by Bethge, Malzahn, Tsagarakis, Caldwell
(FloBaRoID, RAAD 2017; ``kjyv/FloBaRoID: model/kuka_lwr4_identified.urdf``), the modeled
cylinder inertias of :func:`primo.models.lwr.link_inertia`, KUKA's joint, velocity and effort
limits.

Frames match the Drake model of ``primo.models.load("lwr")``: the base ``link0`` on the mounting
plane
(the URDF root, fixed to the world at the origin), link k's frame at its joint, parallel to the
base frame at q = 0, the joint axes ``z, −y, z, y, z, −y, z`` in those frames; the flange tool
(``tool``, welded to ``link7``, :data:`primo.models.lwr.TOOL_MASS`) is included by default, as in
the
registry's ``lwr``. The Drake frames ``ee``, ``tool_tip``, ``shoulder`` and ``elbow`` become
massless links on fixed joints (pinocchio turns them into frames; mass-free links add nothing to
M or h). Collision and visual geometry are left out: the URDF is for dynamics only.
"""

from __future__ import annotations

from pathlib import Path

from primo.models import sdf
from primo.models.lwr import (
    BASE_COM,
    BASE_HEIGHT,
    BASE_MASS,
    LINK_RADIUS,
    LWR_LINKS,
    TOOL_BALL_RADIUS,
    TOOL_MASS,
    TOOL_RADIUS,
    TOOL_SHAPES,
    TOOL_THICKNESS,
    link_inertia,
    tool_tip_offset,
)
from primo.systems.core.errors import UnknownNameError


def _vec(values) -> str:
    return " ".join(f"{float(v):.17g}" for v in values)


def _inertial(mass: float, com, inertia) -> str:
    """URDF ``<inertial>``: CoM [m] in the link frame, central inertia (ixx, iyy, izz) [kg·m²]."""
    ixx, iyy, izz = inertia
    return (
        f'<inertial><origin xyz="{_vec(com)}" rpy="0 0 0"/><mass value="{mass:.17g}"/>'
        f'<inertia ixx="{ixx:.17g}" ixy="0" ixz="0" iyy="{iyy:.17g}" iyz="0" izz="{izz:.17g}"/>'
        "</inertial>"
    )


def _link(name: str, inertial: str = "") -> str:
    return f'<link name="{name}">{inertial}</link>'


def _fixed(name: str, parent: str, child: str, xyz=(0.0, 0.0, 0.0)) -> str:
    return (
        f'<joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{_vec(xyz)}" rpy="0 0 0"/></joint>'
    )


def lwr_urdf(*, tool: bool = True, tool_shape: str = "disc", name: str = "lwr") -> str:
    """The URDF document of the ``lwr`` model (module docstring).

    Args:
        tool: include the flange tool (as ``primo.models.load("lwr")`` does by default).
        tool_shape: ``"disc"`` or ``"ball"`` (:func:`primo.models.lwr.add_chain`): the tool's mass
            distribution and the ``tool_tip`` frame.
        name: the URDF robot name.

    Raises:
        UnknownNameError: an unknown ``tool_shape``.
    """
    if tool_shape not in TOOL_SHAPES:
        raise UnknownNameError("LWR tool shape", tool_shape, TOOL_SHAPES)
    base_inertia = sdf.solid_cylinder_inertia(BASE_MASS, LINK_RADIUS, BASE_HEIGHT)
    elements = [_link("link0", _inertial(BASE_MASS, BASE_COM, base_inertia))]
    parent, offset = "link0", BASE_HEIGHT  # [m] joint k sits `offset` above its parent's frame
    for link in LWR_LINKS:
        elements.append(_link(link.name, _inertial(link.mass, link.com, link_inertia(link))))
        elements.append(
            f'<joint name="{link.name}_joint" type="revolute">'
            f'<parent link="{parent}"/><child link="{link.name}"/>'
            f'<origin xyz="0 0 {offset:.17g}" rpy="0 0 0"/><axis xyz="{_vec(link.axis)}"/>'
            f'<limit lower="{-link.limit:.17g}" upper="{link.limit:.17g}" '
            f'effort="{link.effort:.17g}" velocity="{link.velocity:.17g}"/></joint>'
        )
        parent, offset = link.name, link.length
    flange = LWR_LINKS[-1].name
    frames = {"ee": (flange, 0.0), "shoulder": ("link2", 0.0), "elbow": ("link4", 0.0)}
    if tool:
        if tool_shape == "disc":
            inertia = sdf.solid_cylinder_inertia(TOOL_MASS, TOOL_RADIUS, TOOL_THICKNESS)
            center = -TOOL_THICKNESS / 2  # [m] along z_ee, as in primo.models.lwr.add_chain
        else:
            inertia = sdf.solid_sphere_inertia(TOOL_MASS, TOOL_BALL_RADIUS)
            center = 0.0
        elements.append(_link("tool", _inertial(TOOL_MASS, (0.0, 0.0, 0.0), inertia)))
        elements.append(_fixed("tool_weld", flange, "tool", (0.0, 0.0, center)))
        frames["tool_tip"] = (flange, tool_tip_offset(tool_shape))
    for frame, (attached, z) in frames.items():
        elements.append(_link(frame))
        elements.append(_fixed(f"{frame}_fixed", attached, frame, (0.0, 0.0, z)))
    body = "".join(elements)
    return f'<?xml version="1.0"?><robot name="{name}">{body}</robot>'


def write_lwr_urdf(path: str | Path, **options) -> Path:
    """Writes :func:`lwr_urdf` (``options`` passed on) to ``path`` and returns the path."""
    path = Path(path)
    path.write_text(lwr_urdf(**options))
    return path
