"""Torque controllers: the shared interface, joint PD, task terms, and one subpackage per family."""
