"""Interference scenario family (thesis ch. 4): shaping, GHC, swaps, extended SoT."""
