# Thesis secs. 4.4.3-4.4.4 / Fig. 4.7: GHC (W = I) vs DynGHC (W = M⁻¹) on the 4-DOF point-mass
# arm; task A = tip (y, z), task B = end of link 2 (y, z), PD K = 200, D = 20; six runs
# (α_AB × weighting, α_BA = 1 − α_AB) as six arms side by side in one plant.
model: planar4
duration: 3.0            # [s]
time_step: 0.001         # SAP plant step [s] (joint limits ±π enforced); 0 = continuous
initial_q: [1.15, 0.85, 0.5, 0.6]   # [rad]
kp: 200.0                # [1/s²]
kd: 20.0                 # [1/s]
target_a: [-1.6, 0.0]    # tip (y, z) [m]
target_b: [-0.8, 0.0]    # end of link 2 (y, z) [m]
alphas: [0.0, 0.5, 1.0]  # α_AB
weightings: [dynghc, ghc]
arm_spacing: 0.6         # [m] along x between the arms
effort_limit: 10000.0    # [N·m] in the simulated plant; planar4's default 1000 N·m would clamp the
                         # ~1500 N·m the PD tasks command from q0 (SAP clamps to effort limits)
settle_tolerance: 0.001  # [m]
linearize_weighting: dynghc
linearize_alpha: 0.0
logger:
  rerun: true
  rerun_period: 0.0333
  signal_period: 0.001
