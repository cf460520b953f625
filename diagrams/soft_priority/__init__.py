"""Soft-priority scenario family (thesis ch. 3)."""
