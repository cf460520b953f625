# Thesis sec. 4.3 / Figs. 4.3-4.4: the 11-DOF LWR-like arm under the extended SoT (eq. 4.4 with
# the shaped augmented nullspaces of eq. 4.24, W = M⁻¹): end-effector ▷ elbow ▷ shoulder, 3-D
# position tasks; horizontal circles for the first two, a static target for the shoulder.
# Conflicts (ours; the thesis gives none): the circle centres are 1.03 m apart (> the 0.67 m
# elbow-flange reach), mostly in x and y, so freeing the end-effector's x, then y, hands them
# to the elbow; the shoulder target lies on the shoulder's 0.4 m sphere about j2, at y = +0.3
# against the elbow circle's y = -0.4: 0.97 m from the elbow circle (> the 0.8 m shoulder-elbow
# length) but within reach once the elbow's y is free (0.68 m), so freeing the elbow's y hands
# it to the shoulder.
# Damping: conflicting targets stretch the chain between two task points, where the stacked
# J_aug of eq. 4.24 (it keeps the deactivated rows) loses rank and the exact (J_aug M⁻¹ J_augᵀ)⁻¹
# explodes (torques of 1e5-1e10 N·m without it). Every task inertia and nullspace inverse is
# therefore damped least squares (eq. 2.31), (J M⁻¹ Jᵀ + z² I)⁻¹ with z² = 0.0025 1/kg
# (Λ ≤ 400 kg; J M⁻¹ Jᵀ has eigenvalues 0.03-4.3 1/kg at the home pose), and a joint damping
# level (posture task, K = 0, D = 5 1/s) below the three tasks damps the self-motion that no
# task observes (the freed dimensions).
# The thesis gives the activation sequence of Fig. 4.3 but not its times; ours (70 s):
#   10-12 s ee x → 0; 20-21 s ee y → 0; 30-34 s elbow y → 0;
#   42-44.5 s ee x, y → 0.5 and elbow y → 1; 55-57 s ee x, y → 1.
model: lwr11
duration: 70.0
time_step: 0.001
time_scale: 1.0
initial_q: []
kp: 100.0
kd: 20.0
weighting: dynghc
shaping: acceleration   # T shapes the task accelerations (eq. 4.17) in tasks and nullspaces
damping: 0.05           # z [1/√kg] of the damped task inertias (eq. 2.31)
null_damping: 5.0       # joint damping in the nullspace of the three tasks [1/s]
ee_circle: {center: [-1.0, 0.3, 0.9], radius: 0.15, frequency: 0.1, phase: 0.0}
elbow_circle: {center: [-0.3, -0.4, 1.2], radius: 0.1, frequency: 0.15, phase: 0.0}
shoulder_target: [-0.1, 0.3, 0.555]
ramps:
  - {task: ee, axis: x, t1: 10.0, t2: 12.0, target: 0.0}
  - {task: ee, axis: y, t1: 20.0, t2: 21.0, target: 0.0}
  - {task: elbow, axis: y, t1: 30.0, t2: 34.0, target: 0.0}
  - {task: ee, axis: x, t1: 42.0, t2: 44.5, target: 0.5}
  - {task: ee, axis: y, t1: 42.0, t2: 44.5, target: 0.5}
  - {task: elbow, axis: y, t1: 42.0, t2: 44.5, target: 1.0}
  - {task: ee, axis: x, t1: 55.0, t2: 57.0, target: 1.0}
  - {task: ee, axis: y, t1: 55.0, t2: 57.0, target: 1.0}
phase_skip: 3.0
logger:
  rerun: true
  rerun_period: 0.05
  signal_period: 0.005
