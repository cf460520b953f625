# ANYmal on flat ground (thesis sec. 5.5.2, Fig. 5.11): the torso tracks a horizontal circle
# under PIDC (eq. 5.7, torso-pose impedance eq. 5.17) while the feet are commanded to push into
# the ground; a short lateral push on the torso at 18 s. Every foot must keep contact.
model: anymal
duration: 24.0            # [s]
time_step: 0.0025         # SAP plant step [s]; the controller runs once per step (400 Hz)
mu: 0.8                   # feet/ground Coulomb friction (URDF Gazebo mu)
visuals: primitive        # URDF primitives (rerun cannot draw the .dae meshes)
controller:
  law: impedance          # eq. 5.17: F = Λ_c(ẍ_ref + …) + K x̃ + D x̃̇
  kp: [1000.0, 1000.0, 1000.0, 300.0, 300.0, 300.0]   # K [N/m]×3, [N·m/rad]×3 (x y z rx ry rz)
  kd: [350.0, 350.0, 350.0, 40.0, 40.0, 40.0]         # D [N·s/m]×3, [N·m·s/rad]×3 (≈ critical)
  contact_force: 50.0     # each foot pushes into the ground along −n [N]
  delta: 0.0              # [N·m·s/rad]
  period: 0.0             # 0: torque computed at every plant step, held over it (no extra ZOH)
reference:
  kind: circle
  radius: 0.05            # [m]
  frequency: 0.2          # [Hz] (5 s per revolution)
  ramp_time: 2.0          # blend-in from rest [s]
push:
  force: [0.0, 40.0, 0.0] # lateral push on the torso [N]
  start: 18.0             # [s]
  duration: 0.2           # [s]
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
