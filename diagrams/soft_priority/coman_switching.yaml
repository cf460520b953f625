# Thesis sec. 3.5: tracking as in sec. 3.4 with the tracking priorities λ_A; a DMP force acts
# during [3.5, 4.5) s and the policy selector blends to the force-compensation priorities λ_B
# and back, by a hard switch (eq. 3.8) or a sigmoid (eq. 3.9, k = 0.06 per 1 ms step = 60/s).
# λ_A: Table 3.3 "with R." (γ = 1); λ_B: Table 3.2 "with R." and EEP = EED = 0 (tracking stops).
kind: switching
model: coman_upper
duration: 7.0  # [s]
time_step: 0.0  # [s] continuous: the JVLP barrier with λ_B = 136.8 chatters at a 1 ms discrete step
initial_q: [0.0, 0.0, 0.0, -0.5, -0.2, 0.0, -1.2, -0.2, 0.17, 0.0, -0.6]
controller:
  objectives: [ME, JM, JALP, JALD, JVLP, JVLD, EEP, EED]
  priorities: [0.1, 0.7, 0.0, 0.0, 0.0, 0.4, 365.8, 5.4]
  parameters:
    ee_frame: ee
    ee_axes: xyz
trajectory:
  offsets:
    - [0.04, 0.06, 0.08]
    - [0.0, 0.12, 0.12]
    - [-0.04, 0.06, 0.05]
    - [0.0, 0.0, 0.0]
  segment_durations: [1.5, 1.5, 1.5, 1.5]  # [s]
  start_time: 0.5  # [s]
disturbance:
  enabled: true
  frame: r_forearm_com
  mean_force: 10.0  # [N]
  t_start: 3.5  # [s]
  t_end: 4.5  # [s]
  seed: 0
switching:
  disturbed_priorities: [0.0, 281.2, 0.0, 0.7, 136.8, 0.8, 0.0, 0.0]
  blend: sigmoid
  k: 60.0  # [1/s]
  compare_blends: true
  window_margin: 0.5  # [s]
# Not a learning roll-out (the learned λ_A has JALP = 0, so RShYaw may run into its limit):
# a limit violation does not stop this run (the continuous plant does not enforce limits).
stop_on_limits: false
logger:
  rerun_period: 0.02
