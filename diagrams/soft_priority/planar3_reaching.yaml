# Thesis sec. 3.2: the 3-DOF planar arm (1 kg, 1 m) reaches a target under soft priorities.
# λ_init of Table 3.1a (KEP/KED → EEP/EED, JVL → JVLP); GC has weight 1 and is not listed.
kind: reaching
model: planar3
duration: 4.0  # [s], the thesis' maximum goal duration
# Continuous plant, fixed-step semi-explicit (symplectic) Euler at 2 ms: the controller is
# sampled once per step, like a 500 Hz control loop. It reproduces Drake's error-controlled RK3
# (same rest/failure outcome, d_end within 1 mm on the training goals) at a fraction of the
# cost; a continuous plant also leaves joint limits unenforced, so violations are detected.
time_step: 0.0
integrator: semi_explicit_euler
integrator_step: 0.002  # [s]
initial_q: [-2.0707963267948966, -0.5, 0.5]  # nominal (hanging) + a training displacement [rad]
controller:
  objectives: [ME, JM, LM, AM, JALP, JALD, JVLP, EEP, EED]
  priorities: [0.2, 0.5, 0.5, 1.5, 10.0, 0.5, 15.0, 30.0, 5.0]
  parameters:
    ee_frame: tip
    ee_axes: yz
    joint_limit_margin: 0.3  # [rad]
    velocity_threshold_ratio: 0.7  # JVL band from 1.4 rad/s
    # Per-unit-priority gains (our choices; [26]'s laws are not in the thesis), chosen so that
    # λ_init behaves as sec. 3.2 describes (most goals reach the target and come to rest
    # within 4 s; see README): with λ_KEP = 30, λ_KED = 5 a 30 N/m, 7.5 N·s/m tip impedance
    # whose pull saturates at 4.5 N beyond 15 cm (critically damped near the target).
    ee_kp: 1.0  # [N/m]
    ee_kd: 1.5  # [N·s/m]
    ee_saturation: 0.15  # [m]
    # JM damps the joint momentum at 4 /s per unit priority (λ_JM = 0.5: 2 /s), so the arm's
    # self-motion settles in ~1 s; ME is scaled so that its null-space pull (the gradient of
    # ½‖g‖²) drifts the redundant arm at < 0.05 rad/s: with k_ME = 1 the arm never rests
    # within 4 s (it slides along its self-motion manifold towards minimum gravity effort).
    jm_gain: 4.0  # [1/s]
    me_gain: 0.002  # [1/(N·m)]
reaching:
  target: [0.45, 0.3]  # (y, z) [m]
  rest_velocity: 0.05  # at rest: max |q̇_i| below this for rest_hold [rad/s]
  # "Reaching has converged" = at rest within t_max (sec. 3.2); d_end is then the actual
  # distance (the thesis' α = 15 is what makes a resting-but-far policy score badly).
  converged_distance: 2.0  # [m] (= d_max: any rest counts)
stop_on_limits: true
logger:
  rerun_period: 0.02
  signal_period: 0.004  # [s] a multiple of the integrator step (no extra integrator stops)
