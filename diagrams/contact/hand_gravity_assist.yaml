# Thesis sec. 5.4.4: assisted gravity compensation: impedance with zero stiffness, zero desired
# velocity, damping only; a push moves the box, which stays where it is left and stays grasped.
kind: hand
obj: box
fingertip: plate          # three rubber feet per fingertip (thesis sec. 5.4.1; models/lwr_hand.py)
duration: 5.0
time_step: 0.005         # [s] SAP plant step; the controller runs once per step (200 Hz)
motion:
  squeeze_start: 100.0
  squeeze: 100.0
  lift: 0.0
  circle_diameter: 0.0
controller:
  law: impedance
  kp: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  kd: [100.0, 100.0, 100.0, 10.0, 10.0, 10.0]   # D [N·s/m, N·m·s/rad]
  posture_kp: 0.0        # no posture stiffness: it would pull the object back (τ0 = damping)
  posture_kd: 10.0       # nullspace joint damping [1/s]
push:
  enabled: true
  force: [30.0, 0.0, 0.0]  # [N]
  start: 1.0
  duration: 0.5
  settle: 1.0
  drift_window: 1.0
logger:
  rerun: true
  rerun_period: 0.0333
  signal_period: 0.01    # [s] a multiple of the plant step (no extra controller evaluations)
