"""Simulation: synthetic worlds (scenarios), the simulated radio network runner, metrics and plots."""
