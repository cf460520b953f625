# Thesis sec. 4.2 / Fig. 4.1: projection shaping on the 2-DOF unit-link arm. A static analysis:
# the arm is held at rest (horizontal plane, no actuation) so the run writes a recording; the
# metrics and projection_shaping.png come from the plant's tip Jacobian at q.
model: planar2
duration: 0.1            # [s] of rest for the recording
time_step: 0.0           # continuous plant
q: [0.2617993877991494, 1.0471975511965976]   # (π/12, π/3) [rad]
tau: [0.1, -0.6]         # the projected torque [N·m]
alpha_steps: 6           # α = 1 (red) … 0 (blue), eqs. 4.21/4.22
betas: [1.0, 0.6, 0.3, 0.0, -0.17]   # W_β = diag(β, 1), eq. 4.23: 1 = orthogonal, −0.17 ≈ oblique
logger:
  rerun: true
  rerun_period: 0.02
  signal_period: 0.01
