"""Sources: reference trajectories (ruckig, toppra, ...) and disturbance forces."""
