"""Measurement design: which joint configurations to measure, collision checks, contact poses."""
