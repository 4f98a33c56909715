"""Simulation: the simulated radio network runner, metrics and plots (the synthetic worlds are camnet.world)."""
