"""The kinematic forest's array layout: node-table and scratch-array columns, joint codes.

One job: the column indices shared by the compiled kernels
(:mod:`primo.systems.dynamics.forest_kernels`, :mod:`primo.systems.dynamics.forest_post_passes`)
and the extraction from a plant (:mod:`primo.systems.dynamics.forest_topology`); the forest
itself is :class:`primo.systems.dynamics.kinematic_forest.KinematicForest`.

Array layout (explicit arguments of the kernels; ``forest.arrays`` is the tuple of the first
four): ``nodes_i`` (n × 4 int64, columns :data:`PARENT`, :data:`JOINT_TYPE`, :data:`Q_INDEX`,
:data:`V_INDEX`; node 0 is the world, parents precede children; a floating base's Q_INDEX /
V_INDEX are its first position / velocity, its parent is 0), ``nodes_f`` (n ×
:data:`NODE_FLOAT_SIZE` float64: R_PF' row-major, p_PF' [m] (identity / zero, unused, for a
floating base), mass [kg], p_NNcm [m], central inertia I_Ncm_N [kg·m²] row-major, reflected
inertia, damping (a floating base's angular one), a floating base's translational damping;
node 0's row: the merged mass and CoM, in W, of the bodies welded to the world, which no kernel
moves),
``gravity_W`` (3) [m/s²] and a scratch array ``work`` (n × :data:`WORK_SIZE`). One ``work``
array must not be used by two threads at once
(:meth:`~primo.systems.dynamics.kinematic_forest.KinematicForest.workspace` makes another).
"""

from __future__ import annotations

# ---------------------------------------------------------------------------------------------
# Array layout
# ---------------------------------------------------------------------------------------------
# Columns of nodes_i (int64).
PARENT = 0  # parent node (−1 for node 0, the world)
JOINT_TYPE = 1  # WORLD, REVOLUTE, PRISMATIC, FLOATING or RPY_FLOATING
Q_INDEX = 2  # index of the joint's (first) position in the plant's q (−1: none)
V_INDEX = 3  # index of the joint's (first) velocity in the plant's v (−1: none)
NODE_INT_SIZE = 4

WORLD = 0
REVOLUTE = 1
PRISMATIC = 2
FLOATING = 3  # 6-DoF base, Drake's quaternion_floating: q = [qw qx qy qz x y z], v = [ω_W; v_WBo]
RPY_FLOATING = 4  # 6-DoF base, Drake's rpy_floating: q = [roll pitch yaw x y z], v as FLOATING

# Columns of nodes_f (float64).
_R_PF = 0  # 9: R_PF', row-major (F': the joint's parent-side frame with z = joint axis)
_P_PF = 9  # 3: p_PoFo_P [m]
_MASS = 12  # node mass [kg] (the joint's child body and everything welded to it)
_COM = 13  # 3: p_NoNcm_N [m]
_I_CM = 16  # 9: I_Ncm_N, the central rotational inertia [kg·m²], row-major
_REFLECTED = 25  # reflected rotor inertia ρ·g² [kg·m²] (revolute) or [kg] (prismatic)
_DAMPING = 26  # viscous joint damping [N·m·s/rad] / [N·s/m] (0 unless include_damping);
#                a floating base's angular damping [N·m·s] (on ω)
_DAMPING_T = 27  # a floating base's translational damping [N·s/m] (on v_WBo)
NODE_FLOAT_SIZE = 28

# Columns of the scratch array (per node).
_W_R = 0  # 9: R_WN row-major
_W_P = 9  # 3: p_WNo [m] (in a floating base's tree: p_WNo − p_WBo, see _W_SHIFT)
_W_S = 12  # 6: motion subspace S = [ω; v_Wo] per unit joint rate, about Wo, in W (1-DoF)
_W_V = 18  # 6: spatial velocity V_WN = [ω_WN [rad/s]; v_Wo [m/s]]
_W_A = 24  # 6: spatial acceleration with q̈ = 0, base acceleration [0; −g_W]
_W_F = 30  # 6: RNEA force [n_Wo [N·m]; f [N]], then the subtree's
_W_IC = 36  # 13: (composite) spatial inertia about Wo in W: m, m·p_WoNcm, I_Wo (row-major)
_W_RF = 49  # 9: R_WF' row-major (temporary)
_W_TMP = 58  # 6: temporary spatial vector (I V in the RNEA, I^c S in the CRBA)
_W_X = 64  # 6: temporary motion vector (a column of a floating base's S in the CRBA)
_W_Y = 70  # 6: temporary (Sᵀ I^c S_a of a floating base in the CRBA)
_W_SHIFT = 76  # 3: a floating base's p_WBo [m] (its tree is computed with Bo at Wo)
WORK_SIZE = 79
