"""Robot and scene models and their registry (``primo.models.load(name)``)."""

from primo.models.registry import ModelParts, RobotModel, describe, load, names, register

__all__ = ["ModelParts", "RobotModel", "describe", "load", "names", "register"]
