# The KUKA LWR IV+ moves through five joint-space waypoints (a not-a-knot cubic spline) as fast
# as toppra's TOPP-RA allows under joint velocity, acceleration and torque limits, the torque
# being the inverse dynamics M q̈ + C q̇ − τ_g of the controller's own model (gravity included).
# Three arms side by side: toppra's motion under the eq. 2.12 PD, the same motion under DynGHC
# (end-effector position task above a joint posture task), and a ruckig motion through the same
# waypoints with the same velocity/acceleration limits (stopping at each) under eq. 2.12.
duration: 3.4                 # [s] (ruckig's motion ends at 2.92 s, toppra's at 2.59 s)
time_step: 0.001              # plant step [s]
path:
  waypoints:                  # [rad], joints A1..A7, within the joint limits (±2.97/±2.09 rad)
    - [0.0, 0.3, 0.0, -1.6, 0.0, 0.8, 0.0]
    - [0.6, 0.9, 0.2, -1.0, 0.3, 0.6, 0.3]
    - [1.0, 1.4, 0.3, -0.4, 0.5, 0.3, 0.6]
    - [0.2, 0.6, 0.0, -0.6, 0.0, -0.2, 0.0]
    - [-0.6, -0.4, -0.3, -0.9, -0.4, -0.6, -0.5]
    - [0.0, 0.3, 0.0, -1.6, 0.0, 0.8, 0.0]
  start_time: 0.2             # [s] the motions start here (at rest at the first waypoint)
limits:
  velocity_scale: 1.0         # v_max = 1.0 × the manufacturer's joint velocity limits [rad/s]
  max_acceleration: [20.0]    # a_max [rad/s²], every joint
  torque_limit: true          # toppra's joint-torque constraint on
  torque_scale: 0.4           # τ_max = 0.4 × the effort limits (70.4 N·m on A1/A2, 40 on A3–A5, 15.2 on A6/A7)
  gridpoints: 0               # TOPP-RA grid points; 0 = toppra's automatic choice
pd:                           # eq. 2.12 gains of the two PD runs
  kp: [400.0]                 # K [1/s²]
  kd: [40.0]                  # D [1/s] (critically damped)
dynghc:                       # DynGHC tasks (PD, eq. 2.13)
  kp_ee: 400.0                # [1/s²]
  kd_ee: 40.0                 # [1/s]
  kp_posture: 400.0           # [1/s²]
  kd_posture: 40.0            # [1/s]
ruckig:
  max_jerk: 500.0             # [rad/s³]
  period: 0.001               # [s]
reference_period: 0.001       # knots of the end-effector reference [s]
settle_tolerance: 0.001       # [rad] band around the waypoints for the executed durations
linearize_controller: pd      # `primo linearize`: "pd" or "dynghc"
linearize_waypoint: 0
logger:
  rerun: true
  rerun_period: 0.0333        # [s]
  signal_period: 0.001        # [s]
