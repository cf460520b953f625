"""Benchmarks behind ``primo bench`` (numbers for the README, never assertions)."""
