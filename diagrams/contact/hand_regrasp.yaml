# Issue 16 item 2: the hand holds the 3 kg cylinder at rest (sec. 5.4, PIDC of eq. 5.7, object
# PD); finger arm0 leaves the contact set at 1.0 s, its fingertip moves 25 mm back along the
# contact normal and returns to touch at 2.0 s while arm1-arm3 hold the cylinder by friction
# (a T grasp: the pair's friction balances the third finger, diagrams/contact/regrasp.py).
# mode faded: the squeeze fades with eq. 4.35 before the release and after the touch; hard: the
# contact set and the force distribution switch in one tick. The metrics also run the other mode.
kind: hand
obj: cylinder
fingertip: plate          # three rubber feet per fingertip (thesis sec. 5.4.1; models/lwr_hand.py)
duration: 3.0            # [s]
time_step: 0.005         # [s] SAP plant step; the controller runs once per step (200 Hz)
motion:
  lift: 0.0               # held at rest
  circle_diameter: 0.0
controller:
  law: pd
  kp: [400.0, 400.0, 400.0, 400.0, 400.0, 400.0]   # [1/s²]
  kd: [40.0, 40.0, 40.0, 40.0, 40.0, 40.0]         # [1/s]
  posture_kp: 25.0       # [1/s²] nullspace posture; the released finger's tracking gain (GS.5)
  posture_kd: 10.0       # [1/s]
  state_source: estimated  # from the three holding fingertips
regrasp:
  mode: faded
  finger: arm0
  fade_start: 0.5         # [s] t0
  release: 1.0            # [s] t1
  touch: 2.0              # [s] t3
  fade_in: 0.5            # [s] t4 - t3
  away_distance: 0.025    # [m]
  away_duration: 0.4      # [s] each way
  pair_squeeze: 100.0     # [N] arm1, arm3
  third_squeeze: 50.0     # [N] arm2 in the 3-finger hold
  release_squeeze: 50.0   # [N] arm0 in the 4-finger hold (arm2: 50 + 50)
  compare_modes: true
  linearize_hold: three
logger:
  rerun: true
  rerun_period: 0.0333
  signal_period: 0.005   # [s] every plant step (the torque rate |Δτ/Δt| at the switches)
