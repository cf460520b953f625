# Monte Carlo fault studies (issue 13, item 4): each study case draws its parameters from a
# seeded generator; `primo batch show` (and `--report`) gives the success rate with its 95 %
# Wilson interval and the worst run. Each study's breaking point along its main fault is found
# by a bisection case (breaking_point). Success criteria are stated here, per study.
name: robustness
description: Monte Carlo fault studies (success rates with Wilson intervals)
cases:
# The hand holding the 9.2 kg box through the lift and the circle (hand_box_circle, 8 s) with
# four faults at once: the controller's object mass wrong by up to ±20 % (±1.84 kg); the real
# fingertip–object friction μ ∈ [0.5, 1.0] (contact_mu; the controller keeps believing 1.0);
# encoder noise σ ∈ [0, 1e-3] rad on the joints the estimator reads (fingertip positions come
# from them: 1e-3 rad ≈ 0.7 mm per axis at a fingertip; one noise realization, seed 0, scaled);
# and a 0.2 s push of 20…60 N on the box in a uniformly random direction (an isotropic 3-D
# Gaussian, normalized) starting between 2.5 and 7 s. Success: the box is held — dropped by
# less than 5 mm and no fingertip drifting more than 5 mm over it (a slip) — and the circle is
# tracked within 5 mm RMS (2.65 mm nominal).
- id: hand_faults
  scenario: hand_box_circle
  overrides: [logger.rerun=false, push.enabled=true, push.duration=0.2]
  parameters:
    controller.object_mass_error: !Uniform {min: -1.84, max: 1.84}
    contact_mu: !Uniform {min: 0.5, max: 1.0}
    sensor_noise.position_std: !Uniform {min: 0.0, max: 0.001}
    push.force: !GaussianVector {mean: [0.0, 0.0, 0.0], stddev: [1.0, 1.0, 1.0]}
    push.magnitude: !Uniform {min: 20.0, max: 60.0}
    push.start: !Uniform {min: 2.5, max: 7.0}
  samples: 50
  seed: 1
  success:
  - {metric: object_drop_max, max: 0.005}
  - {metric: contact_drift_max, max: 0.005}
  - {metric: circle_rms_error, max: 0.005}
# Its breaking point along the main fault: the largest underestimate of the box's mass (no
# other fault) the hand survives by the same criteria, bisected between 0 and −1.84 kg to 10 g.
- id: hand_mass_breaking_point
  scenario: hand_box_circle
  overrides: [logger.rerun=false]
  breaking_point: {parameter: controller.object_mass_error, survives: 0.0, fails: -1.84,
                   tolerance: 0.01, points_per_round: 2, max_rounds: 6}
  success:
  - {metric: object_drop_max, max: 0.005}
  - {metric: contact_drift_max, max: 0.005}
  - {metric: circle_rms_error, max: 0.005}
# And along the push: the largest downward push (0.2 s at 4 s) the hand survives on the most
# slippery contact of the study (μ = 0.5), bisected between 20 N and 120 N to 1 N.
- id: hand_push_breaking_point
  scenario: hand_box_circle
  overrides: [logger.rerun=false, push.enabled=true, push.duration=0.2, push.start=4.0,
              'push.force=[0.0, 0.0, -1.0]', contact_mu=0.5]
  breaking_point: {parameter: push.magnitude, survives: 20.0, fails: 120.0, tolerance: 1.0,
                   points_per_round: 2, max_rounds: 5}
  success:
  - {metric: object_drop_max, max: 0.005}
  - {metric: contact_drift_max, max: 0.005}
  - {metric: circle_rms_error, max: 0.005}
# ANYmal tracking its torso circle (anymal_circle, 24 s) with a 0.2 s push on the torso of
# 20…120 N in a uniformly random horizontal direction (push.horizontal_direction: a 2-D
# isotropic Gaussian, normalized; push.magnitude on its own), starting between 14 and 19 s, the controller's torso mass
# wrong by ±20 % (controller.base_mass_error) and the ground friction μ ∈ [0.4, 1.0].
# Success: every foot keeps contact (no lift-off, slip < 5 mm), the robot does not fall, and
# the torso is back within 10 mm of the circle in ≤ 2 s.
- id: anymal_push
  scenario: anymal_circle
  overrides: [logger.rerun=false]
  parameters:
    mu: !Uniform {min: 0.4, max: 1.0}
    push.horizontal_direction: !GaussianVector {mean: [0.0, 0.0], stddev: [1.0, 1.0]}
    push.magnitude: !Uniform {min: 20.0, max: 120.0}
    push.start: !Uniform {min: 14.0, max: 19.0}
    controller.base_mass_error: !Uniform {min: -0.2, max: 0.2}
  samples: 50
  seed: 2
  success:
  - {metric: kept_contact, min: 1.0}
  - {metric: fell, max: 0.0}
  - {metric: recovery_time, max: 2.0}
# Its breaking point: the largest lateral push (+y, at 18 s, nominal mass and μ = 0.8) that
# ANYmal survives by the same criteria, bisected between 20 N and 120 N to 1 N.
- id: anymal_push_breaking_point
  scenario: anymal_circle
  overrides: [logger.rerun=false, 'push.force=[0.0, 1.0, 0.0]']
  breaking_point: {parameter: push.magnitude, survives: 20.0, fails: 120.0, tolerance: 1.0,
                   points_per_round: 2, max_rounds: 5}
  success:
  - {metric: kept_contact, min: 1.0}
  - {metric: fell, max: 0.0}
  - {metric: recovery_time, max: 2.0}
# planar4 (planar4_ghc, 3 s, the DynGHC loop with A ▷ B: alphas=[0], weightings=[dynghc]) with
# each link mass of the controller's model wrong by up to ±20 % (controller_mass_error, one
# per link). Success: both tasks settle to 1 mm (settle_tolerance) within the 3 s (their final
# errors below 1 mm, and staying there: a finite settle_time). Without an
# integral term a gravity-model error leaves a steady task error of e·g/K-like size, so the
# success rate says how much model error "settles to 1 mm" tolerates.
- id: planar4_mass_error
  scenario: planar4_ghc
  overrides: [logger.rerun=false, 'alphas=[0.0]', 'weightings=[dynghc]']
  parameters:
    controller_mass_error: !UniformVector {min: [-0.2, -0.2, -0.2, -0.2], max: [0.2, 0.2, 0.2, 0.2]}
  samples: 50
  seed: 4
  success:
  - {metric: dynghc_a000.final_error_A, max: 0.001}
  - {metric: dynghc_a000.final_error_B, max: 0.001}
  - {metric: dynghc_a000.settle_time, max: 3.0}
# Its breaking point: the largest error of all four masses at once (too heavy) that still
# settles to 1 mm, bisected between 0 and +20 % to 0.05 %.
- id: planar4_mass_error_breaking_point
  scenario: planar4_ghc
  overrides: [logger.rerun=false, 'alphas=[0.0]', 'weightings=[dynghc]']
  breaking_point: {parameter: controller_mass_error, as_list: true, survives: 0.0, fails: 0.2,
                   tolerance: 0.0005, points_per_round: 2, max_rounds: 6}
  success:
  - {metric: dynghc_a000.final_error_A, max: 0.001}
  - {metric: dynghc_a000.final_error_B, max: 0.001}
  - {metric: dynghc_a000.settle_time, max: 3.0}
# LWR wiping (lwr_wiping, 8 s, PIDC only: compare_sot=false) on a table whose surface is up to
# 5 mm higher or lower than the controller's nominal surface (wiping.surface_height_error; the
# tool starts pressed into it or above it) with surface friction μ ∈ [0.1, 0.5]
# (wiping.table_mu; 0.2 nominal). Success: after the 1.5 s transient (wiping.skip) the normal
# force stays within ±0.5 N of the 5 N commanded (pidc_contact_force_error_max, 1 ms samples).
- id: wiping_surface
  scenario: lwr_wiping
  overrides: [logger.rerun=false, wiping.compare_sot=false, wiping.skip=1.5]
  parameters:
    wiping.surface_height_error: !Uniform {min: -0.005, max: 0.005}
    wiping.table_mu: !Uniform {min: 0.1, max: 0.5}
  samples: 50
  seed: 3
  success:
  - {metric: pidc_contact_force_error_max, max: 0.5}
# Its breaking point: the lowest surface (the tool starts above it and falls) for which the
# force still settles within ±0.5 N after 1.5 s, bisected between 0 and −0.1 m to 0.5 mm.
- id: wiping_height_breaking_point
  scenario: lwr_wiping
  overrides: [logger.rerun=false, wiping.compare_sot=false, wiping.skip=1.5]
  breaking_point: {parameter: wiping.surface_height_error, survives: 0.0, fails: -0.1,
                   tolerance: 0.0005, points_per_round: 2, max_rounds: 6}
  success:
  - {metric: pidc_contact_force_error_max, max: 0.5}
