"""Robot and scene models and their registry (``primo.models.load(name)``).

One module per robot, written from published numbers (cited in the file), each defining
``MODELS = {name: ModelEntry(add, description)}``; ``registry.MODEL_REGISTRY`` declares which
module defines which name. A new robot: its module plus one line there.
"""

from primo.models.registry import ModelParts, RobotModel, describe, load, names, register

__all__ = ["ModelParts", "RobotModel", "describe", "load", "names", "register"]
