# Thesis sec. 5.1 (Figs. 5.1-5.3): the LWR presses its tool with 5 N on a table while the tool
# tip follows a circle of radius 0.1 m in x-y, orientation held, posture as secondary task.
# The metrics simulate PIDC and the Stack-of-Tasks baseline (eq. 2.41).
kind: wiping
duration: 8.0            # [s] (two circles)
time_step: 0.001         # [s]
# "lagged": SAP's convex friction model lifts a sliding point contact off the table (normal
# velocity ~ mu |v_t| per step), which makes the normal force impulsive (std ~ 20 N per sample).
contact_approximation: lagged
wiping:
  scheme: pidc
  compare_sot: true
  force: 5.0             # [N]
  radius: 0.1            # [m]
  frequency: 0.25        # [Hz]
  tool: ball             # one contact point at the tool tip (a flat disc rocks on its rim)
  kp: [2500.0]           # [1/s²]
  kd: [100.0]            # [1/s]
  orientation_kp: 10000.0
  orientation_kd: 200.0
  posture_kp: 25.0
  posture_kd: 10.0
  table_mu: 0.2
  force_ramp: 0.2        # [s]
  force_kp: 0.0
  force_ki: 50.0         # [1/s] integral feedback of the measured normal force
  skip: 1.0              # [s]
logger:
  rerun: true
  rerun_period: 0.0333
  signal_period: 0.001
