"""camnet — calibrate and steer networks of real cameras."""

__version__ = "0.1.0"
