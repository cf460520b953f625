"""Recording: the rerun logger."""
