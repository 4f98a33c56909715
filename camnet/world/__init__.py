"""Synthetic worlds with ground truth: cameras at known poses and what moves among them (the LED wand), and
textured multi-view scenes (`textured`) for calibration from scene features.

Used by the simulator (`camnet.sim`) and by the mock camera driver (`mock://`); imports nothing of either."""
