"""Monitors and estimators: object-state estimation, sensor noise."""
