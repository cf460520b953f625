# Thesis sec. 5.4.3 (Fig. 5.9): the 3 kg cylinder held at rest; at t = 1 s the simulated object
# gains 3 kg (an extra downward force 3 kg * g on its CoM); the controller's object model is
# then increased in three 1 kg steps. The object must return to its target height.
kind: hand
obj: cylinder
fingertip: plate          # three rubber feet per fingertip (thesis sec. 5.4.1; models/lwr_hand.py)
duration: 10.0
time_step: 0.005         # [s] SAP plant step; the controller runs once per step (200 Hz)
motion:
  squeeze_start: 100.0
  squeeze: 100.0
  lift: 0.0
  circle_diameter: 0.0
controller:
  law: impedance          # eq. 5.17: F = Λ(...) + K x̃ + D x̃̇
  kp: [1000.0, 1000.0, 1000.0, 100.0, 100.0, 100.0]  # K [N/m, N·m/rad]
  kd: [200.0, 200.0, 200.0, 20.0, 20.0, 20.0]        # D [N·s/m, N·m·s/rad]
  # Nullspace posture PD. No lift here, so K = 25 (the box's 5 tips the plates in its lift):
  # its nullspace pole is no longer the slowest mode of the height (K = 5: the error before each
  # model update was −20.5 / −19.1 / −11.3 mm in the short run, 25: −17.9 / −14.2 / −7.6 mm, the
  # thirds of the 3 kg the model misses). With fingertip: sphere use 400 / 40.
  posture_kp: 25.0       # [1/s²]
  posture_kd: 10.0       # [1/s]
mass_change:
  enabled: true
  time: 1.0               # [s]
  mass: 3.0               # [kg]
  update_times: [3.0, 5.0, 7.0]
  update_step: 1.0        # [kg]
logger:
  rerun: true
  rerun_period: 0.0333
  signal_period: 0.01    # [s] a multiple of the plant step (no extra controller evaluations)
