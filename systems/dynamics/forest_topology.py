"""The kinematic forest's topology walk: node tables of a float ``MultibodyPlant``.

One job: :func:`forest_tables` walks a finalized plant's joint graph from the world (welds
composed away, free bodies and floating bases recognized, inertias merged per node by the
parallel-axis theorem, reflected rotor inertias and damping read) and returns the keyword
arguments of :class:`~primo.systems.dynamics.kinematic_forest.KinematicForest` (what is
accepted: that module's docstring; the table layout: :mod:`primo.systems.dynamics.forest_layout`);
anything outside the supported set raises :class:`UnsupportedForestError`.
"""

from __future__ import annotations

import numpy as np

from primo.systems.core.errors import ModelError
from primo.systems.dynamics.forest_layout import (
    _COM,
    _DAMPING,
    _DAMPING_T,
    _I_CM,
    _MASS,
    _P_PF,
    _R_PF,
    _REFLECTED,
    FLOATING,
    NODE_FLOAT_SIZE,
    PRISMATIC,
    REVOLUTE,
    RPY_FLOATING,
    V_INDEX,
    WORLD,
)


class UnsupportedForestError(ModelError):
    """A plant (or a body/frame asked for) is outside what :class:`KinematicForest` models.

    Attributes:
        element: the name of the offending joint, body, frame or force element.
        reason: why it is not supported.
    """

    def __init__(self, element: str, reason: str):
        self.element = element
        self.reason = reason
        super().__init__(f"kinematic forest: {element}: {reason}")


FREE_JOINT_TYPES = ("quaternion_floating", "rpy_floating")
MOVING_JOINT_TYPES = {"revolute": REVOLUTE, "prismatic": PRISMATIC}
FLOATING_JOINT_TYPES = {"quaternion_floating": FLOATING, "rpy_floating": RPY_FLOATING}


def joint_label(joint) -> str:
    """``joint 'name' (type)`` for error messages."""
    return f"joint {joint.name()!r} ({joint.type_name()})"


def body_label(body) -> str:
    """``body 'name'`` for error messages."""
    return f"body {body.name()!r}"


def _joint_damping(joint, context, include_damping: bool) -> np.ndarray:
    """The joint's damping vector (one entry per velocity); ≠ 0 needs ``include_damping``."""
    damping = np.asarray(joint.GetDampingVector(context), dtype=float)
    if np.any(damping != 0.0) and not include_damping:
        shown = f"{damping[0]:g}" if damping.size == 1 else str(damping.tolist())
        raise UnsupportedForestError(
            joint_label(joint),
            f"damping {shown} ≠ 0 (Drake's bias term excludes it); pass include_damping=True "
            "to add D v to h",
        )
    return damping


def _inverse(X: np.ndarray) -> np.ndarray:
    """Inverse of a 4×4 rigid transform."""
    inverse = np.eye(4)
    inverse[:3, :3] = X[:3, :3].T
    inverse[:3, 3] = -X[:3, :3].T @ X[:3, 3]
    return inverse


def forest_tables(plant, context=None, *, include_damping: bool = False) -> dict:
    """The keyword arguments of ``KinematicForest`` (the node tables) for ``plant``.

    Args:
        plant: a finalized ``MultibodyPlant_[float]``.
        context: a context of ``plant`` whose parameters (inertias, frame offsets, damping,
            rotor inertias) are used; default: the plant's default context.
        include_damping: add the joints' viscous damping to h (h = C v − τ_g + D v);
            otherwise damping ≠ 0 on a forest joint is refused.

    Raises:
        UnsupportedForestError: naming the joint, body or force element outside the
            supported set (:mod:`primo.systems.dynamics.kinematic_forest`).
    """
    # pydrake is imported lazily (start-up speed of the kernels' importers).
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.plant import MultibodyPlant_
    from pydrake.multibody.tree import (
        BodyIndex,
        ForceElementIndex,
        ModelInstanceIndex,
        UniformGravityFieldElement_,
    )

    if not isinstance(plant, MultibodyPlant_[float]):
        raise UnsupportedForestError(type(plant).__name__, "a float MultibodyPlant is required")
    if not plant.is_finalized():
        raise UnsupportedForestError("plant", "the plant must be finalized")
    if context is None:
        context = plant.CreateDefaultContext()
    for index in range(plant.num_force_elements()):
        element = plant.get_force_element(ForceElementIndex(index))
        if not isinstance(element, UniformGravityFieldElement_[float]):
            raise UnsupportedForestError(
                f"force element {type(element).__name__}",
                "only the uniform gravity field is supported",
            )
    gravity_field = plant.gravity_field()
    for index in range(plant.num_model_instances()):
        instance = ModelInstanceIndex(index)
        if not gravity_field.is_enabled(instance):
            raise UnsupportedForestError(
                f"model instance {plant.GetModelInstanceName(instance)!r}",
                "gravity disabled for a model instance is not supported",
            )
    gravity_W = np.array(gravity_field.gravity_vector(), dtype=float)

    world = plant.world_body().index()
    joints = [plant.get_joint(j) for j in plant.GetJointIndices()]
    incident: dict[int, list] = {}
    for joint in joints:
        for body in (joint.parent_body(), joint.child_body()):
            incident.setdefault(int(body.index()), []).append(joint)

    # Free bodies: a floating joint from the world to a body with nothing else attached
    # (the caller's DoFs); with bodies attached the joint is a FLOATING base node.
    free_bodies: dict[int, str] = {}
    free_velocity_starts: list[int] = []
    free_position_starts: list[int] = []
    floating_joints: set[int] = set()
    for joint in joints:
        if joint.type_name() not in FREE_JOINT_TYPES:
            continue
        child = joint.child_body()
        if joint.parent_body().index() != world:
            raise UnsupportedForestError(
                joint_label(joint), "a floating joint must connect a body to the world"
            )
        others = [j for j in incident[int(child.index())] if j.index() != joint.index()]
        if not others:
            free_bodies[int(child.index())] = child.name()
            free_velocity_starts.append(joint.velocity_start())
            free_position_starts.append(joint.position_start())
            continue
        if joint.frame_on_parent().index() != plant.world_frame().index():
            raise UnsupportedForestError(
                joint_label(joint),
                f"floating base with its parent frame {joint.frame_on_parent().name()!r} "
                "(only the world frame is supported)",
            )
        if joint.frame_on_child().index() != child.body_frame().index():
            raise UnsupportedForestError(
                joint_label(joint),
                f"floating base with its child frame {joint.frame_on_child().name()!r} "
                f"(only the body frame of {child.name()!r} is supported)",
            )
        floating_joints.add(int(joint.index()))
    for joint in joints:
        kind = joint.type_name()
        if kind not in FREE_JOINT_TYPES and kind not in MOVING_JOINT_TYPES and kind != "weld":
            raise UnsupportedForestError(
                joint_label(joint),
                "unsupported joint type (supported: revolute, prismatic, weld, free bodies)",
            )

    def pose(frame) -> np.ndarray:
        return frame.CalcPoseInBodyFrame(context).GetAsMatrix4()

    # Breadth-first over the joint graph from the world: parents precede children.
    nodes_i_rows = [[-1, WORLD, -1, -1]]
    nodes_f_rows = [np.zeros(NODE_FLOAT_SIZE)]
    body_nodes = {int(world): 0}
    X_NB = {int(world): np.eye(4)}
    used_joints: set[int] = set()
    queue = [int(world)]
    while queue:
        body_index = queue.pop(0)
        for joint in incident.get(body_index, []):
            kind = joint.type_name()
            floating = int(joint.index()) in floating_joints
            if int(joint.index()) in used_joints or (kind in FREE_JOINT_TYPES and not floating):
                continue
            used_joints.add(int(joint.index()))
            parent, child = int(joint.parent_body().index()), int(joint.child_body().index())
            outboard = child if parent == body_index else parent
            if outboard in body_nodes:
                raise UnsupportedForestError(
                    joint_label(joint), "closes a kinematic loop (not supported)"
                )
            if floating:  # world → body frame (checked above): the node frame is B
                row_f = np.zeros(NODE_FLOAT_SIZE)
                row_f[_R_PF : _R_PF + 9] = np.eye(3).ravel()  # unused (F = W)
                damping = _joint_damping(joint, context, include_damping)
                if np.any(damping[:3] != damping[0]) or np.any(damping[3:] != damping[3]):
                    raise UnsupportedForestError(
                        joint_label(joint),
                        f"damping {damping.tolist()}: only one angular and one "
                        "translational coefficient are supported",
                    )
                row_f[_DAMPING] = damping[0]
                row_f[_DAMPING_T] = damping[3]
                body_nodes[outboard] = len(nodes_i_rows)
                nodes_i_rows.append(
                    [
                        0,
                        FLOATING_JOINT_TYPES[kind],
                        joint.position_start(),
                        joint.velocity_start(),
                    ]
                )
                nodes_f_rows.append(row_f)
                X_NB[outboard] = np.eye(4)
                queue.append(outboard)
                continue
            X_PF = pose(joint.frame_on_parent())
            X_CM = pose(joint.frame_on_child())
            if kind == "weld":
                X_PC = X_PF @ joint.X_FM().GetAsMatrix4() @ _inverse(X_CM)
                X_inboard_outboard = X_PC if parent == body_index else _inverse(X_PC)
                body_nodes[outboard] = body_nodes[body_index]
                X_NB[outboard] = X_NB[body_index] @ X_inboard_outboard
                queue.append(outboard)
                continue
            if parent != body_index:
                raise UnsupportedForestError(
                    joint_label(joint),
                    "its child body is closer to the world than its parent body (reversed joint)",
                )
            axis = joint.revolute_axis() if kind == "revolute" else joint.translation_axis()
            R_FFz = RotationMatrix.MakeFromOneVector(np.asarray(axis, float), 2)
            X_FFz = RigidTransform(R_FFz, np.zeros(3)).GetAsMatrix4()
            X_PnFz = X_NB[body_index] @ X_PF @ X_FFz  # parent node frame → F'
            row_f = np.zeros(NODE_FLOAT_SIZE)
            row_f[_R_PF : _R_PF + 9] = X_PnFz[:3, :3].ravel()
            row_f[_P_PF : _P_PF + 3] = X_PnFz[:3, 3]
            row_f[_DAMPING] = _joint_damping(joint, context, include_damping)[0]
            body_nodes[outboard] = len(nodes_i_rows)
            nodes_i_rows.append(
                [
                    body_nodes[body_index],
                    MOVING_JOINT_TYPES[kind],
                    joint.position_start(),
                    joint.velocity_start(),
                ]
            )
            nodes_f_rows.append(row_f)
            # X_NC = X_MN⁻¹ X_CM⁻¹ with X_MN = X_FF' (N is M rotated like F').
            X_NB[outboard] = _inverse(X_FFz) @ _inverse(X_CM)
            queue.append(outboard)
    for index in range(plant.num_bodies()):
        if index not in body_nodes and index not in free_bodies:
            body = plant.get_body(BodyIndex(index))
            raise UnsupportedForestError(body_label(body), "not connected to the world")

    nodes_i = np.array(nodes_i_rows, dtype=np.int64)
    nodes_f = np.array(nodes_f_rows, dtype=float)
    # Merge the spatial inertias of each node's bodies: m, center of mass and central
    # inertia in the node frame (parallel-axis theorem). Node 0 (frame W) gets the bodies
    # welded to the world: no kernel moves them; forest_centroidal_kernel counts their
    # mass in the system's CoM (as Drake's CalcCenterOfMassPositionInWorld does).
    members: dict[int, list[tuple[float, np.ndarray, np.ndarray]]] = {}
    for index, node in body_nodes.items():
        if index == int(world):  # node 0 keeps the world-static bodies, not the world
            continue
        body = plant.get_body(BodyIndex(index))
        M_BBo_B = body.CalcSpatialInertiaInBodyFrame(context)
        mass = float(M_BBo_B.get_mass())
        p_BoBcm_B = np.asarray(M_BBo_B.get_com(), float)
        I_Bo_B = M_BBo_B.CalcRotationalInertia().CopyToFullMatrix3()
        I_Bcm_B = I_Bo_B - mass * (
            p_BoBcm_B @ p_BoBcm_B * np.eye(3) - np.outer(p_BoBcm_B, p_BoBcm_B)
        )
        X = X_NB[index]
        R_NB = X[:3, :3]
        members.setdefault(node, []).append(
            (mass, X[:3, :3] @ p_BoBcm_B + X[:3, 3], R_NB @ I_Bcm_B @ R_NB.T)
        )
    for node, parts in members.items():
        mass = sum(m for m, _, _ in parts)
        com = sum(m * c for m, c, _ in parts) / mass if mass > 0 else np.zeros(3)
        I_cm = np.zeros((3, 3))
        for m, c, I_c in parts:
            d = c - com
            I_cm += I_c + m * (d @ d * np.eye(3) - np.outer(d, d))
        nodes_f[node, _MASS] = mass
        nodes_f[node, _COM : _COM + 3] = com
        nodes_f[node, _I_CM : _I_CM + 9] = I_cm.ravel()

    joint_nodes = {int(nodes_i[k, V_INDEX]): k for k in range(1, len(nodes_i))}
    for actuator_index in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(actuator_index)
        reflected = float(actuator.calc_reflected_inertia(context))
        if reflected == 0.0:
            continue
        joint = actuator.joint()
        if joint.type_name() not in MOVING_JOINT_TYPES:
            raise UnsupportedForestError(
                f"actuator {actuator.name()!r}",
                f"reflected inertia on {joint_label(joint)} is not supported",
            )
        nodes_f[joint_nodes[joint.velocity_start()], _REFLECTED] += reflected

    return dict(
        nq=plant.num_positions(),
        nv=plant.num_velocities(),
        nodes_i=nodes_i,
        nodes_f=nodes_f,
        gravity_W=gravity_W,
        free_velocity_starts=free_velocity_starts,
        free_position_starts=free_position_starts,
        body_nodes=body_nodes,
        X_NB=X_NB,
        free_bodies=free_bodies,
        plant=plant,
        context=context,
    )
