"""The thesis' artificial, highly redundant 11-joint LWR-like arm (thesis Sec. 4.3.1, Fig. 4.2).

The thesis describes it only as "a highly redundant light-weight robot (LWR) with 11 rotational
joints inspired by the KUKA LWR manipulator" with three 3-D Cartesian tasks — "the end-effector
as primary task and 'elbow', 'shoulder' as secondary and third objective" (Sec. 4.3.1); no
dimensions or mass data are given. This model is therefore built from the KUKA LWR IV+ link
modules of :mod:`primo.models.lwr` (their lengths, identified masses/CoMs, modeled inertias,
limits):

- The LWR alternates roll (z) and pitch (±y) joints: links 1..7 = roll, pitch, roll, pitch,
  roll, pitch(wrist), roll(flange). The 11-joint chain keeps that alternation and inserts two more
  copies of the LWR's upper-arm roll–pitch module pair (links 3 and 4: a 0.2 m roll segment then
  a 0.2 m pitch segment, A3/A4 data) after link 4:
  ``1, 2, 3, 4, 3, 4, 3, 4, 5, 6, 7`` → joints j1..j11 with axes
  ``z, −y, z, y, z, y, z, y, z, −y, z``.
  (The duplicated pitch joints keep the LWR's A4 axis sign +y; signs only flip the q convention.)
- So it has 6 roll and 5 pitch joints; at q = 0 the joints are at heights 0.11, 0.31, 0.51,
  0.71, 0.91, 1.11, 1.31, 1.51, 1.71, 1.90 m and j11/the flange at 1.978 m
  (= 0.31 + 3·0.4 + 0.39 + 0.078).
- Effort limits: the thesis gives none; each joint's is its LWR module's limit scaled by the
  ratio of the static stretched-arm moment it carries to the LWR joint's (>= 1; see
  ``LWR11_EFFORT_LIMITS``), so the 2 m arm keeps the LWR's torque margin against gravity.
- Task frames, spread along the chain like the LWR's A2/A4/flange: ``shoulder`` at j4 (moved by
  j1..j3, i.e. a 2-D sphere around j2 — the third, lowest-priority task cannot be fully
  achieved, as in the thesis' conflicting-task design), ``elbow`` at j8 (moved by j1..j7) and
  ``ee`` at the flange (z out of the flange).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from primo.models import sdf
from primo.models.lwr import LWR_LINKS, ChainLink, add_chain, set_default_joint_angles, with_names
from primo.models.registry import ModelEntry, ModelParts

# LWR link modules (0-based indices into LWR_LINKS) of the 11 joints, base to flange.
LWR11_MODULES = (0, 1, 2, 3, 2, 3, 2, 3, 4, 5, 6)


def stretched_moments(links: Sequence[ChainLink]) -> np.ndarray:
    """Static moment Σ_{i ≥ k} m_i (z_i − z_k) [kg·m] of the links above each joint k.

    z are heights in the upright stack (joint k at the sum of the lengths below it, CoM i at its
    joint height + com_z): the gravity torque / g at a pitch joint when the chain is stretched
    horizontally.
    """
    z_joint = np.concatenate([[0.0], np.cumsum([link.length for link in links])[:-1]])
    z_com = z_joint + np.array([link.com[2] for link in links])
    mass = np.array([link.mass for link in links])
    return np.array([np.sum(mass[k:] * (z_com[k:] - z_joint[k])) for k in range(len(links))])


def _scaled_efforts() -> tuple[float, ...]:
    # The thesis gives no actuator data for this artificial arm. Each joint gets its LWR module's
    # effort limit scaled by the ratio of the static stretched-arm moment it carries here to the
    # one the LWR joint carries (never below the LWR's), so the taller arm keeps the LWR's
    # torque margin against gravity; the distal joints (same chain above them) keep the LWR's.
    lwr_moment = stretched_moments(LWR_LINKS)
    modules = [LWR_LINKS[k] for k in LWR11_MODULES]
    moment = stretched_moments(modules)
    return tuple(
        link.effort * max(1.0, moment[j] / lwr_moment[k])
        for j, (k, link) in enumerate(zip(LWR11_MODULES, modules))
    )


LWR11_EFFORT_LIMITS = _scaled_efforts()  # [N·m]
LWR11_LINKS: tuple[ChainLink, ...] = tuple(
    replace(link, effort=effort)
    for link, effort in zip(
        with_names(
            [LWR_LINKS[k] for k in LWR11_MODULES],
            [f"link{i + 1}" for i in range(len(LWR11_MODULES))],
        ),
        LWR11_EFFORT_LIMITS,
    )
)
# Non-singular home posture [rad]: the pitch joints bend the chain into a gentle arc.
LWR11_DEFAULT_Q = (0.0, 0.3, 0.0, -0.5, 0.0, -0.4, 0.0, -0.4, 0.0, 0.5, 0.0)
SHOULDER_JOINT = 4  # 1-based joint index the shoulder frame sits at
ELBOW_JOINT = 8


def add_lwr11(plant: MultibodyPlant, *, tool: bool = False) -> ModelParts:
    """Registry add function of ``lwr11``: the 11-joint LWR-like arm at the origin (``lwr11``)."""
    extra = [
        sdf.frame("shoulder", f"link{SHOULDER_JOINT}"),
        sdf.frame("elbow", f"link{ELBOW_JOINT}"),
    ]
    instance = add_chain(plant, "lwr11", LWR11_LINKS, tool=tool, extra_elements=extra)
    set_default_joint_angles(plant, instance, LWR11_LINKS, LWR11_DEFAULT_Q)
    return ModelParts(
        instances={"lwr11": instance},
        frame_names={k: (k, instance) for k in ("ee", "elbow", "shoulder")},
        default_q=None,  # the joints' default angles (LWR11_DEFAULT_Q)
        description="artificial 11-joint LWR-like arm (thesis Sec. 4.3, Fig. 4.2)",
    )


# This module's models: the registry (primo.models.registry.MODEL_REGISTRY) declares their names.
MODELS = {
    "lwr11": ModelEntry(add_lwr11, "artificial 11-joint LWR-like arm (thesis Sec. 4.3, Fig. 4.2)"),
}
