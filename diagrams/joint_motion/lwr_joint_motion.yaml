# The KUKA LWR IV+ follows a ruckig joint-space motion through posture targets under the
# joint-space inverse-dynamics PD controller of thesis eq. 2.12 (`make demo` runs it).
model: lwr
duration: 9.0            # [s]
time_step: 0.001         # plant step [s]
initial_q: [0.0, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0]   # [rad]
controller:
  kp: [400.0]            # K [1/s²] (ω_n = 20 rad/s)
  kd: [40.0]             # D [1/s] (critically damped: D = 2 √K)
motion:
  targets:               # posture targets [rad], each commanded for segment_duration
    - [0.6, 0.8, -0.4, -1.4, 0.5, 0.8, 0.3]
    - [-0.5, 0.3, 0.5, -0.8, -0.6, 1.0, -0.4]
    - [0.0, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0]
  segment_duration: 3.0  # [s]
  velocity_scale: 0.5    # of the manufacturer's joint velocity limits
  max_acceleration: 2.0  # [rad/s²]
  max_jerk: 10.0         # [rad/s³]
  period: 0.001          # [s]
logger:
  rerun: true
  rerun_period: 0.0333
  signal_period: 0.001
linearize_target: -1
seed: 0
