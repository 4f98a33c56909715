"""Synthetic worlds with ground truth: cameras at known poses and what moves among them (the LED wand).

Used by the simulator (`camnet.sim`) and by the mock camera driver (`mock://`); imports nothing of either."""
