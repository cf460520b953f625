# Monte Carlo fault studies (issue 13, item 4): each case draws its parameters from a seeded
# generator; `primo batch show` reports the success rate with its 95 % Wilson interval and the
# first failed run. Success criteria are stated here, per study.
name: robustness
description: Monte Carlo fault studies (success rates with Wilson intervals)
cases:
# The hand holding the 9.2 kg box through the lift and the circle (hand_box_circle, 8 s) with
# the controller's object mass wrong by up to ±20 % (±1.84 kg). Success: the box is held
# (dropped by less than 5 mm) and the circle is tracked within 5 mm RMS (3 mm nominal).
- id: hand_mass_error
  scenario: hand_box_circle
  overrides: [logger.rerun=false]
  parameters: {controller.object_mass_error: !Uniform {min: -1.84, max: 1.84}}
  samples: 50
  seed: 1
  success:
  - {metric: object_drop_max, max: 0.005}
  - {metric: circle_rms_error, max: 0.005}
# ANYmal tracking its torso circle (anymal_circle, 24 s) with a random ground friction
# μ ∈ [0.4, 1.0] and a 0.2 s lateral push on the torso, components uniform in ±120 N
# (a box, not a fixed magnitude), starting between 14 and 19 s. Success: every foot keeps
# contact, the robot does not fall, and the torso is back within 5 mm of the circle in ≤ 2 s.
- id: anymal_push
  scenario: anymal_circle
  overrides: [logger.rerun=false]
  parameters:
    mu: !Uniform {min: 0.4, max: 1.0}
    push.force: !UniformVector {min: [-120.0, -120.0, 0.0], max: [120.0, 120.0, 0.0]}
    push.start: !Uniform {min: 14.0, max: 19.0}
  samples: 50
  seed: 2
  success:
  - {metric: kept_contact, min: 1.0}
  - {metric: fell, max: 0.0}
  - {metric: recovery_time, max: 2.0}
