"""Contact forces: the heuristics of secs. 5.4.1, 5.5.2 and the friction-cone margins.

One job: desired contact forces (:func:`centroid_contact_forces`, the grasp heuristic of sec.
5.4.1; :func:`pushing_contact_forces`, feet pushing down, sec. 5.5.2) and their check against
Coulomb friction cones (:func:`cone_margin`, compiled and shared with the controller's
diagnostics; :func:`friction_cone_margins`, sec. 5.5.1). Force sign:
:mod:`primo.systems.controllers.pidc.contact`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from primo.systems.controllers.pidc.contact import ContactError
from primo.systems.numerics.jit import njit


def centroid_contact_forces(p_WC: np.ndarray, magnitudes) -> np.ndarray:
    """Forces [N] (B × 3) toward the centroid of all contacts, of the given magnitudes.

    The thesis's grasp heuristic (sec. 5.4.1): "contact forces are heuristically chosen such
    that they point towards the center of all contacts and contact torques are not applied".

    Raises:
        ContactError: no contacts, a negative magnitude or a contact at the centroid.
    """
    p_WC = np.asarray(p_WC, dtype=float).reshape(-1, 3)
    n = p_WC.shape[0]
    if n == 0:
        raise ContactError("centroid_contact_forces: no contacts")
    f = _magnitudes(magnitudes, n, "centroid_contact_forces")
    d = p_WC.sum(axis=0) / n - p_WC
    length = np.sqrt((d * d).sum(axis=1))
    if length.min() < 1e-9:
        raise ContactError("centroid_contact_forces: a contact coincides with the centroid")
    return f[:, None] * d / length[:, None]


def _magnitudes(magnitudes, n: int, name: str) -> np.ndarray:
    """Force magnitudes as an n-vector, finite and ≥ 0 (raises ContactError)."""
    f = np.asarray(magnitudes, dtype=float)
    if f.shape != (n,):
        f = np.broadcast_to(f, (n,))
    if n and not (f.min() >= 0 and math.isfinite(f.sum())):
        raise ContactError(f"{name}: magnitudes must be finite and ≥ 0, got {f}")
    return f


def pushing_contact_forces(normals_W: np.ndarray, magnitudes) -> np.ndarray:
    """Forces [N] (B × 3) pushing into each surface, F_i = −f_i n_i (feet push down, sec. 5.5.2).

    ``normals_W`` are the outward unit normals of the contacted surfaces (ground: +z).
    """
    n = np.asarray(normals_W, dtype=float).reshape(-1, 3)
    f = _magnitudes(magnitudes, n.shape[0], "pushing_contact_forces")
    return -f[:, None] * _unit_rows(n, "normals_W")


def _unit_rows(n: np.ndarray, name: str) -> np.ndarray:
    length = np.sqrt((n * n).sum(axis=1))
    if length.size and not (length.min() >= 1e-12 and math.isfinite(length.sum())):
        raise ContactError(f"{name}: zero or non-finite normal")
    return n / length[:, None]


@njit
def cone_margin(f0, f1, f2, n0, n1, n2, mu):
    """(f_n, ‖f_t‖, μ f_n − ‖f_t‖) of a force F on a surface with unit outward normal n [N].

    f_n = −n·F (> 0: pushing into the surface), f_t = F + f_n n; the one formula of
    :func:`friction_cone_margins` and the controller's compiled diagnostics (numba).
    """
    fn_signed = f0 * n0 + f1 * n1 + f2 * n2
    t0, t1, t2 = f0 - fn_signed * n0, f1 - fn_signed * n1, f2 - fn_signed * n2
    tangential = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    return -fn_signed, tangential, mu * -fn_signed - tangential


@dataclass(frozen=True)
class FrictionReport:
    """Friction-cone check of desired contact forces.

    Attributes:
        normal_force: f_n = −n·F per contact [N] (> 0: pushing into the surface).
        tangential_force: ‖F − (n·F) n‖ per contact [N].
        margin: μ f_n − ‖f_t‖ per contact [N] (≥ 0 inside the cone).
        inside: per contact, margin ≥ 0 and f_n > 0.
        all_inside: every contact inside its cone.
    """

    normal_force: np.ndarray
    tangential_force: np.ndarray
    margin: np.ndarray
    inside: np.ndarray
    all_inside: bool


def friction_cone_margins(forces_W: np.ndarray, normals_W: np.ndarray, mu) -> FrictionReport:
    """Margins of forces the robot exerts on surfaces with outward normals n and friction μ.

    A force is inside the (Coulomb) cone when it pushes into the surface (f_n = −n·F > 0) and
    ‖f_t‖ ≤ μ f_n; the margin μ f_n − ‖f_t‖ [N] is reported per contact (negative: outside,
    flagged in ``inside``). For the hand use the object's surface normals at the contacts.

    Raises:
        ContactError: shape mismatch, μ < 0, or a non-finite force.
    """
    F = np.asarray(forces_W, dtype=float).reshape(-1, 3)
    n = _unit_rows(np.asarray(normals_W, dtype=float).reshape(-1, 3), "normals_W")
    if n.shape != F.shape:
        raise ContactError(f"friction_cone_margins: forces {F.shape} vs normals {n.shape}")
    if not math.isfinite(F.sum()):
        raise ContactError("friction_cone_margins: non-finite force")
    mu = np.asarray(mu, dtype=float)
    if mu.shape != (F.shape[0],):
        mu = np.broadcast_to(mu, (F.shape[0],))
    if mu.size and mu.min() < 0:
        raise ContactError(f"friction_cone_margins: negative friction coefficient {mu}")
    normal, tangential, margin = np.empty(F.shape[0]), np.empty(F.shape[0]), np.empty(F.shape[0])
    for i in range(F.shape[0]):
        normal[i], tangential[i], margin[i] = cone_margin(
            F[i, 0], F[i, 1], F[i, 2], n[i, 0], n[i, 1], n[i, 2], float(mu[i])
        )
    inside = (margin >= 0) & (normal > 0)
    return FrictionReport(normal, tangential, margin, inside, bool(inside.all()))
