"""Infrastructure every system shares: primo's error classes, port helpers, scalar types."""
