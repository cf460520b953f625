"""Soft priorities (thesis ch. 3): the mixer, the objective controllers and the goal costs."""
