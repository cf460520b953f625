# Every registered scenario at its full length (the thesis experiments as the YAMLs state
# them; the `-m slow` runs): `make regress-full` compares it with analysis/golden/full.yaml.
name: full
description: every registered scenario at full length (golden-metric regression)
cases:
- {id: anymal_circle, scenario: anymal_circle, overrides: [logger.rerun=false]}
- {id: anymal_ramp, scenario: anymal_ramp, overrides: [logger.rerun=false]}
- {id: anymal_foot_lift, scenario: anymal_foot_lift, overrides: [logger.rerun=false]}
- {id: coman_force, scenario: coman_force, overrides: [logger.rerun=false]}
- {id: coman_switching, scenario: coman_switching, overrides: [logger.rerun=false]}
- {id: coman_tracking, scenario: coman_tracking, overrides: [logger.rerun=false]}
- {id: hand_box_circle, scenario: hand_box_circle, overrides: [logger.rerun=false]}
- {id: hand_cylinder_mass_change, scenario: hand_cylinder_mass_change, overrides: [logger.rerun=false]}
- {id: hand_regrasp, scenario: hand_regrasp, overrides: [logger.rerun=false]}
- {id: hand_gravity_assist, scenario: hand_gravity_assist, overrides: [logger.rerun=false]}
- {id: lwr11_extended_sot, scenario: lwr11_extended_sot, overrides: [logger.rerun=false]}
- {id: lwr_joint_motion, scenario: lwr_joint_motion, overrides: [logger.rerun=false]}
- {id: lwr_priority_swap, scenario: lwr_priority_swap, overrides: [logger.rerun=false]}
- {id: lwr_toppra_motion, scenario: lwr_toppra_motion, overrides: [logger.rerun=false]}
- {id: lwr_wiping, scenario: lwr_wiping, overrides: [logger.rerun=false]}
- {id: planar2_shaping, scenario: planar2_shaping, overrides: [logger.rerun=false]}
- {id: planar3_reaching, scenario: planar3_reaching, overrides: [logger.rerun=false]}
- {id: planar4_ghc, scenario: planar4_ghc, overrides: [logger.rerun=false]}
