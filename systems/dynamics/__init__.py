"""Rigid-body model terms: Drake calls (model_terms) and the compiled kinematic forest."""
