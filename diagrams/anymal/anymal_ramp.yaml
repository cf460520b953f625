# ANYmal standing on the two 45° inclined surfaces (thesis sec. 5.5.3): torso impedance
# compliant in x (along the valley) and stiff in y and z; a sustained push in x gives a
# mass-spring-damper response (static deflection F/K_x) while all feet keep contact thanks to the
# commanded contact forces. `--set controller.contact_force=0` reproduces the thesis's failure.
model: anymal_ramp
duration: 5.0             # [s]
time_step: 0.0025         # SAP plant step [s]; the controller runs once per step (400 Hz)
mu: 0.8                   # feet/ramp Coulomb friction (URDF Gazebo mu; < tan 45°)
visuals: primitive        # URDF primitives (rerun cannot draw the .dae meshes)
controller:
  law: impedance          # eq. 5.17: F = Λ_c(ẍ_ref + …) + K x̃ + D x̃̇
  kp: [400.0, 4000.0, 4000.0, 300.0, 300.0, 300.0]    # K: compliant x, stiff y z [N/m]; [N·m/rad]
  kd: [225.0, 700.0, 700.0, 40.0, 40.0, 40.0]         # D ≈ 2√(K m), m = 31.5 kg [N·s/m]; [N·m·s/rad]
  contact_force: 150.0    # each foot pushes into its surface along −n [N]
  delta: 0.0              # [N·m·s/rad]
  period: 0.0             # 0: torque computed at every plant step, held over it (no extra ZOH)
reference:
  kind: hold
  offset: [0.0, 0.0, 0.0] # [m]
push:
  force: [60.0, 0.0, 0.0] # push along the valley (the compliant axis) [N]
  start: 1.0              # [s]
  duration: 2.0           # [s]
metrics:
  contact_check_start: 0.05   # [s]
  recovery_tolerance: 0.005   # [m]
  slip_tolerance: 0.005       # [m]
  fall_height: 0.1            # [m]
logger:
  rerun: true
  rerun_period: 0.0333
  signal_period: 0.005
seed: 0
