"""Calibration: file formats, two-view pose with the wand constraint, bundle adjustment, the central solve."""
