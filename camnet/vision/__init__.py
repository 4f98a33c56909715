"""Vision: the LED wand detector (with ROI tracking), intrinsics calibration and import, snapshots."""
