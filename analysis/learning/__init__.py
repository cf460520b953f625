"""Learning soft priorities with CMA-ES (thesis sec. 3.1): the loop, the experiments."""
