# Thesis sec. 5.4.2 (Fig. 5.7): four LWRs hold the 9.2 kg octagonal box by friction only
# (mu = 1), lift it by 0.1 m (minimum jerk) and track a horizontal circle of 0.1 m diameter
# under Cartesian PD on the object (underactuated PIDC, eq. 5.7, with the object dynamics).
kind: hand
obj: box
fingertip: plate          # three rubber feet per fingertip (thesis sec. 5.4.1; models/lwr_hand.py)
duration: 8.0            # [s] (lift, then one circle of 5 s)
time_step: 0.005         # [s] SAP plant step; the controller runs once per step (200 Hz)
motion:
  squeeze_start: 100.0   # [N] per finger
  squeeze: 100.0         # [N]
  squeeze_ramp: 0.3      # [s]
  lift: 0.1              # [m]
  lift_start: 0.5        # [s]
  lift_duration: 1.5     # [s]
  circle_diameter: 0.1   # [m]
  circle_start: 2.5      # [s]
  circle_frequency: 0.2  # [Hz]
controller:
  law: pd
  kp: [400.0, 400.0, 400.0, 400.0, 400.0, 400.0]   # [1/s²]
  kd: [40.0, 40.0, 40.0, 40.0, 40.0, 40.0]         # [1/s]
  # Nullspace posture: damping only (thesis eq. 5.16, τ0 = −δ q̇, plus h). A posture stiffness
  # pulls toward the fixed default_q (the grasp before the lift); the controller's point
  # contacts let it rotate the plates, the plates' feet do not, so after the 0.1 m lift its
  # torque is held by the plates' moments and ≈ 2.2 N per finger down on the box (K = 5:
  # 8.6 N, a 2.2 mm height error; issue 17). With fingertip: sphere use 400 / 40 (keeps them
  # from rolling).
  posture_kp: 0.0        # [1/s²]
  posture_kd: 10.0       # [1/s]
  neglect_object: false   # true: m_o = 0, I_o = 0 in the controller
  state_source: estimated
logger:
  rerun: true
  rerun_period: 0.0333
  signal_period: 0.01    # [s] a multiple of the plant step (no extra controller evaluations)
