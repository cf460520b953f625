"""Scenario family ``lwr_joint_motion``: ruckig joint motion under joint PD."""
