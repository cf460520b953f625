# ANYmal lifts its left front foot and puts it back (4 → 3 → 4 contacts, issue 16 item 2) under
# the Ψ-shaped PIDC, levels [swing foot, torso pose, leg posture]. schedule.mode: faded fades the
# foot's force out, releases it into a swing task on top of Ψ and swaps that task below the
# torso (eqs. 4.35–4.36), and the reverse at touchdown; hard switches all of it in one step.
model: anymal
duration: 3.2             # [s]: t1 = 1.1, touchdown 1.9, loaded 2.1, at rest from 2.9
time_step: 0.0025         # SAP plant step [s]; the controller runs once per step (400 Hz)
mu: 0.8                   # feet/ground Coulomb friction
visuals: primitive
controller:
  law: impedance          # torso pose, eq. 5.17
  kp: [1000.0, 1000.0, 1000.0, 300.0, 300.0, 300.0]   # K [N/m]×3, [N·m/rad]×3
  kd: [350.0, 350.0, 350.0, 40.0, 40.0, 40.0]         # D [N·s/m]×3, [N·m·s/rad]×3
  swing_kp: 400.0         # swing-foot PD [1/s²]
  swing_kd: 40.0          # [1/s]
  posture_kp: 25.0        # [1/s²]
  posture_kd: 10.0        # [1/s]
schedule:
  mode: faded             # faded | hard
  foot: LF
  shift_start: 0.3        # t0 [s]
  release: 1.1            # t1 [s]
  swing_duration: 0.8     # [s]
  swap_duration: 0.15     # eq. 4.35 swap after t1 and before touchdown [s]
  load_duration: 0.2      # the landed foot is loaded again (eq. 4.35 cosine) before the torso returns [s]
  return_duration: 0.8    # torso back [s]
  apex: 0.07              # lift height [m]
  touchdown_depth: 0.003  # the swing reference ends 3 mm below the start: the foot lands [m]
  release_share: 0.1      # 10 % of the foot's force left at t1, released in one step (faded)
com_shift_fraction: 0.6   # CoM target: 60 % of the way to the stance triangle's centroid
swing_point_offset: 0.05  # swing task point: 5 cm up the foot frame z from the sole centre [m]
metrics:
  transition_window: 0.1  # [s]
  slip_tolerance: 0.005   # [m]
  fall_height: 0.1        # [m]
logger:
  rerun: true
  rerun_period: 0.0333
  signal_period: 0.0025   # every control tick (torque jumps are per tick)
seed: 0
