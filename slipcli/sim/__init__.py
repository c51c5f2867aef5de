"""Simulated logs with known truth (eqs. (1)-(5))."""
