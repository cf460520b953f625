# Every registered scenario, short, with its YAML's own seeds: the suite `make test` compares
# with the golden metrics in analysis/golden/regression.yaml (`primo batch compare`).
# tests/test_batch.py fails when a registered scenario is missing here.
# Workers take the cases in this order: the longest first (wall times measured on 1 worker),
# so the last case to finish is a short one. lwr_priority_swap runs its two weightings as two
# cases (their metrics are bit-identical to one run of both: six independent arms).
name: regression
description: every registered scenario for a short time (golden-metric regression)
cases:
- {id: lwr_priority_swap_dynghc, scenario: lwr_priority_swap, duration: 1.0,
   overrides: ['weightings=[dynghc]']}
- {id: lwr_priority_swap_ghc, scenario: lwr_priority_swap, duration: 1.0,
   overrides: ['weightings=[ghc]']}
- {id: planar4_ghc, scenario: planar4_ghc, duration: 1.0}
- {id: anymal_foot_lift_faded, scenario: anymal_foot_lift, duration: 0.9,
   overrides: [com_shift_fraction=0.4, schedule.shift_start=0.05, schedule.release=0.55,
               schedule.swing_duration=0.3, schedule.swap_duration=0.075, schedule.load_duration=0.1,
               schedule.return_duration=0.6, schedule.apex=0.04, schedule.mode=faded, logger.rerun=false]}
- {id: anymal_foot_lift_hard, scenario: anymal_foot_lift, duration: 0.9,
   overrides: [com_shift_fraction=0.4, schedule.shift_start=0.05, schedule.release=0.55,
               schedule.swing_duration=0.3, schedule.swap_duration=0.075, schedule.load_duration=0.1,
               schedule.return_duration=0.6, schedule.apex=0.04, schedule.mode=hard, logger.rerun=false]}
- {id: anymal_ramp, scenario: anymal_ramp, duration: 1.0}
- {id: anymal_circle, scenario: anymal_circle, duration: 1.0}
- {id: lwr_toppra_motion, scenario: lwr_toppra_motion, duration: 1.0}
- {id: lwr_wiping, scenario: lwr_wiping, duration: 1.0}
- {id: lwr11_extended_sot, scenario: lwr11_extended_sot, duration: 1.0}
- {id: coman_switching, scenario: coman_switching, duration: 0.5}
- {id: hand_regrasp, scenario: hand_regrasp, duration: 1.0,
   overrides: [regrasp.fade_start=0.15, regrasp.release=0.35, regrasp.away_duration=0.15,
               regrasp.touch=0.7, regrasp.fade_in=0.2, logger.rerun=false]}
- {id: hand_gravity_assist, scenario: hand_gravity_assist, duration: 1.0}
- {id: coman_force, scenario: coman_force, duration: 0.5}
- {id: hand_box_circle, scenario: hand_box_circle, duration: 1.0}
- {id: hand_cylinder_mass_change, scenario: hand_cylinder_mass_change, duration: 1.0}
- {id: coman_tracking, scenario: coman_tracking, duration: 0.5}
- {id: lwr_joint_motion, scenario: lwr_joint_motion, duration: 1.0}
- {id: planar3_reaching, scenario: planar3_reaching, duration: 1.0}
- {id: planar2_shaping, scenario: planar2_shaping, duration: 1.0}
