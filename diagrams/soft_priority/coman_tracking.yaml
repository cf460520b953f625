# Thesis sec. 3.4: COMAN's right forearm tip follows a 7 s minimum-jerk 3-D trajectory
# (segments through waypoints relative to the start position). K = 8, λ_init of Table 3.3.
kind: tracking
model: coman_upper
duration: 7.0  # [s]
time_step: 0.001  # [s]
initial_q: [0.0, 0.0, 0.0, -0.5, -0.2, 0.0, -1.2, -0.2, 0.17, 0.0, -0.6]
controller:
  objectives: [ME, JM, JALP, JALD, JVLP, JVLD, EEP, EED]
  priorities: [0.2, 0.5, 10.0, 0.5, 15.0, 0.1, 15.0, 0.1]
  parameters:
    ee_frame: ee
    # Per-unit gains (our choices, see systems/controllers/soft/objectives.py): k_ME scales ME's gradient of
    # ½‖g‖², k_JM is JM's damping rate; with these, λ_init splits the torque between ME, JM
    # and EEP about as Table 3.3 "Initial" does (ME 32 %, JM 36 %, EEP 30 % here against
    # 25 %, 17 %, 31 %). With k_ME = k_JM = 1, ME alone made 59 %.
    me_gain: 0.1  # [1/(N·m)]
    jm_gain: 10.0  # [1/s]
    ee_axes: xyz
trajectory:
  offsets:  # waypoints − x_ee(q0) [m] (checked feasible by IK in tests/test_soft_priority_scenarios.py)
    - [0.04, 0.06, 0.08]
    - [0.0, 0.12, 0.12]
    - [-0.04, 0.06, 0.05]
    - [0.0, 0.0, 0.0]
  segment_durations: [1.5, 1.5, 1.5, 1.5]  # [s]
  start_time: 0.5  # [s]
score:
  gamma_regularization: 1.0
logger:
  rerun_period: 0.02
