"""PIDC (thesis ch. 5): contact kernels, the controller, contact-force QP, object dynamics."""
