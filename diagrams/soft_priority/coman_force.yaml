# Thesis sec. 3.3: COMAN's 11-DOF upper body keeps its posture for 5 s under a smooth random
# force (four 1-D DMPs, 10 N average) on the right forearm CoM. K = 6, λ_init of Table 3.2.
kind: force
model: coman_upper
duration: 5.0  # [s]
time_step: 0.001  # [s]
# Waist straight, right arm bent forward (manipulable, gravity loaded), left arm hanging [rad].
# Order: WaistLat, WaistSag, WaistYaw, RShSag, RShLat, RShYaw, RElbj, LShSag, LShLat, LShYaw, LElbj
initial_q: [0.0, 0.0, 0.0, -0.5, -0.2, 0.0, -1.2, -0.2, 0.17, 0.0, -0.6]
controller:
  objectives: [ME, JM, JALP, JALD, JVLP, JVLD]
  priorities: [0.2, 0.5, 10.0, 0.5, 15.0, 0.1]
  parameters:
    ee_frame: ee
    # Per-unit gains (our choices, see systems/controllers/soft/objectives.py): k_ME scales ME's gradient of
    # ½‖g‖², k_JM is JM's damping rate; with these, λ_init splits the torque between ME, JM
    # about as Table 3.2 "Initial" does (ME 35 %, JM 33 % here against 34 %, 42 %).
    # With k_ME = k_JM = 1, ME alone made 59 %.
    me_gain: 0.1  # [1/(N·m)]
    jm_gain: 10.0  # [1/s]
disturbance:
  enabled: true
  frame: r_forearm_com
  mean_force: 10.0  # [N]
  t_start: 0.0
  t_end: 5.0
  seed: 0
score:
  gamma_regularization: 1.0
logger:
  rerun_period: 0.02
