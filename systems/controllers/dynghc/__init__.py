"""Shaped projections and DynGHC (thesis ch. 4): projector kernels, the controller, Ψ schedules."""
