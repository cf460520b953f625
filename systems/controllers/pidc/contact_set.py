"""Contact sets on a RobotModel: the Drake layer of the contact kernels (thesis sec. 2.3, ch. 5).

One job: :class:`ContactSet` evaluates the contact quantities of named task frames at one state
(:class:`ContactKinematics`: the grasp matrix G and its rate, J_ee, J_c of eq. 2.36 (relative)
or sec. 5.5.1 (absolute) and J̇_c q̇, in the thesis's row order) from the kernels of
:mod:`primo.systems.controllers.pidc.contact`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from primo.systems.controllers.pidc.contact import (
    ContactError,
    drake_to_thesis_rows,
    end_effector_jacobian,
    grasp_matrix,
    grasp_matrix_rate,
    partial_grasp_matrix,
    relative_constraint_bias,
    relative_constraint_jacobian,
)
from primo.systems.core.errors import UnknownNameError


@dataclass(frozen=True)
class ContactPoint:
    """One contact: a named task frame of the model and its kind.

    Attributes:
        frame: task-frame name of the :class:`primo.models.registry.RobotModel` (e.g.
            ``"arm0.fingertip"``, ``"LF_FOOT"``).
        kind: ``"point"`` (3 rows: position only, forces only) or ``"full"`` (6 rows [v; ω],
            wrench [f; m]).
    """

    frame: str
    kind: str = "point"


@dataclass
class ContactKinematics:
    """Contact quantities at one state (thesis row order; world-aligned contact frames).

    Attributes:
        J_ee: stacked contact Jacobians (eq. 2.37; eq. 5.12 with the object rows last).
        Jdot_ee_v: J̇_ee q̇.
        J_c: constraint Jacobian (eq. 2.36 relative or J_ee absolute).
        Jdot_c_v: J̇_c q̇.
        J_c_rows: a full-row-rank constraint Jacobian with the same nullspace as J_c, or
            ``None``. With the virtual object contact, null(G) is spanned by Z = [I; −G_a]
            (G = [G_a, I₆]), so range(J_cᵀ) = range(J_eeᵀZ) and J_c_rows = J_a − G_aᵀ J_O: the
            contact twists relative to the object (rigid-grasp velocity error). Cheaper to
            factorize (no rank decision) than eq. 2.36's rank-deficient J_c.
        Jdot_c_rows_v: d/dt(J_c_rows) q̇, or ``None``.
        G: grasp matrix (eq. 2.35/5.11) or ``None`` (absolute mode without an object).
        G_dot: Ġ or ``None``.
        p_WC: contact positions (B × 3) [m]; p_WO: object CoM position (3) or ``None``.
        rows: per contact, the row slice of J_ee.
    """

    J_ee: np.ndarray
    Jdot_ee_v: np.ndarray
    J_c: np.ndarray
    Jdot_c_v: np.ndarray
    J_c_rows: np.ndarray | None
    Jdot_c_rows_v: np.ndarray | None
    G: np.ndarray | None
    G_dot: np.ndarray | None
    p_WC: np.ndarray
    p_WO: np.ndarray | None
    rows: list[slice]


class ContactSet:
    """A set of contacts on a model: evaluates J_ee, G, J_c and their rates via ModelTerms.

    Args:
        model: the :class:`primo.models.registry.RobotModel` (for the frame names).
        contacts: the contacts (at least one unless ``allow_empty``).
        mode: ``"relative"`` (eq. 2.36, needs ``object_frame``) or ``"absolute"`` (sec. 5.5.1).
        object_frame: task-frame name of the object (CoM frame), e.g. ``"object"``.
        virtual_object: append the virtual object contact (eqs. 5.11–5.12); for a model whose
            object is a free body with six virtual joints (``lwr_hand``).
        allow_empty: accept an empty set (flight phase; J_c has 0 rows, N_c = I).

    Raises:
        ContactError: empty set (without ``allow_empty``), unknown kind, relative without object.
        UnknownNameError: an unknown frame name (lists the valid ones).
    """

    def __init__(
        self,
        model,
        contacts: Sequence[ContactPoint],
        *,
        mode: str = "absolute",
        object_frame: str | None = None,
        virtual_object: bool = False,
        allow_empty: bool = False,
    ):
        self.contacts = list(contacts)
        if not self.contacts and not allow_empty:
            raise ContactError("ContactSet: empty contact set (pass allow_empty=True for flight)")
        if mode not in ("relative", "absolute"):
            raise UnknownNameError("contact mode", mode, ["relative", "absolute"])
        for contact in self.contacts:
            if contact.kind not in ("point", "full"):
                raise UnknownNameError("contact kind", contact.kind, ["point", "full"])
        if mode == "relative" and object_frame is None:
            raise ContactError("ContactSet: the relative constraint (eq. 2.36) needs object_frame")
        if virtual_object and object_frame is None:
            raise ContactError(
                "ContactSet: the virtual object contact (eq. 5.11) needs object_frame"
            )
        self.mode = mode
        self.virtual_object = virtual_object
        self.frames = [model.frame(contact.frame) for contact in self.contacts]
        self.object_frame = model.frame(object_frame) if object_frame is not None else None
        self.nv = model.plant.num_velocities()
        self.points = [contact.kind == "point" for contact in self.contacts]

    def evaluate(self, terms) -> ContactKinematics:
        """All contact quantities at the state of ``terms`` (a :class:`ModelTerms`)."""
        v = terms.v()
        J_blocks, bias_blocks, rows, p_WC = [], [], [], []
        start = 0
        for frame, point in zip(self.frames, self.points):
            if point:
                J = terms.jacobian_translational(frame)
                bias = terms.jdot_v_translational(frame)
            else:
                J = drake_to_thesis_rows(terms.jacobian_spatial(frame))
                bias = drake_to_thesis_rows(terms.jdot_v_spatial(frame))
            J_blocks.append(J)
            bias_blocks.append(bias)
            rows.append(slice(start, start + J.shape[0]))
            start += J.shape[0]
            p_WC.append(terms.position(frame))
        p_WO = J_O = None
        if self.object_frame is not None:
            p_WO = terms.position(self.object_frame)
            J_O = drake_to_thesis_rows(terms.jacobian_spatial(self.object_frame))
            if self.virtual_object:
                J_blocks.append(J_O)
                bias_blocks.append(drake_to_thesis_rows(terms.jdot_v_spatial(self.object_frame)))
                rows.append(slice(start, start + 6))
        if J_blocks:
            J_ee = end_effector_jacobian(J_blocks)
            Jdot_ee_v = np.concatenate(bias_blocks)
        else:
            J_ee = np.zeros((0, self.nv), dtype=np.asarray(v).dtype)
            Jdot_ee_v = np.zeros(0, dtype=np.asarray(v).dtype)
        p_WC = np.array(p_WC).reshape(-1, 3)
        G = G_dot = None
        if self.object_frame is not None and (self.contacts or self.virtual_object):
            G = grasp_matrix(
                [partial_grasp_matrix(p - p_WO, point=pt) for p, pt in zip(p_WC, self.points)],
                virtual_object=self.virtual_object,
            )
            v_O = J_O[:3] @ v
            r_dot = [J_blocks[i][:3] @ v - v_O for i in range(len(self.contacts))]
            G_dot = grasp_matrix_rate(r_dot, self.points, self.virtual_object)
        J_rows = Jdot_rows_v = None
        if self.mode == "relative" and G is not None:
            J_c = relative_constraint_jacobian(G, J_ee)
            Jdot_c_v = relative_constraint_bias(G, G_dot, J_ee, Jdot_ee_v, v)
            if self.virtual_object:
                n_a = J_ee.shape[0] - 6
                G_a, G_a_dot = G[:, :n_a], G_dot[:, :n_a]
                J_rows = J_ee[:n_a] - G_a.T @ J_ee[n_a:]
                Jdot_rows_v = (
                    Jdot_ee_v[:n_a] - G_a_dot.T @ (J_ee[n_a:] @ v) - G_a.T @ Jdot_ee_v[n_a:]
                )
        else:
            J_c, Jdot_c_v = J_ee, Jdot_ee_v
        return ContactKinematics(
            J_ee, Jdot_ee_v, J_c, Jdot_c_v, J_rows, Jdot_rows_v, G, G_dot, p_WC, p_WO, rows
        )


# ---------------------------------------------------------------------------------------------
# Contact forces: heuristics and friction-cone margins
# ---------------------------------------------------------------------------------------------
