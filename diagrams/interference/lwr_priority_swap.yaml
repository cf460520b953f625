# Thesis secs. 4.4.3/4.4.5 / Fig. 4.8: the KUKA LWR with conflicting static targets for the
# end-effector (A) and the elbow (B) and a joint posture (C), starting at rest under
# Ψ_{A▷B▷C} (eq. 4.34) and swapping A and B with the sigmoid of eqs. 4.35-4.36.
# The thesis gives no targets or gains for this experiment; these are ours: the elbow target
# lies on the 0.4 m sphere about the shoulder (reachable), 0.59 m from the end-effector target
# (more than the 0.468 m elbow-flange length, so A and B conflict).
model: lwr
duration: 5.5                              # [s]
time_step: 0.001                           # [s]
transition_durations: [0.1, 1.0, 4.0]      # [s]
transition_start: 0.5                      # [s]
weightings: [dynghc, ghc]
ee_target: [-0.55, -0.25, 0.45]            # [m]
elbow_target: [-0.2, 0.2, 0.5929]          # [m]
posture: [0.0, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0]   # [rad]
kp_cartesian: 100.0
kd_cartesian: 20.0
kp_posture: 25.0
kd_posture: 10.0
start_q: [-0.379923, 0.852852, 1.199964, -1.555905, -0.745658, -0.00002, 0.211606]  # near rest (a 12 s settle run)
settle_duration: 1.5                       # settle run from start_q under Ψ_{A▷B▷C} [s]
arm_spacing: 2.0                           # [m]
linearize_weighting: dynghc
logger:
  rerun: true
  rerun_period: 0.0333
  signal_period: 0.001
