"""Tracking with PTZ cameras: the PTZ camera model (ptz_model), and later the Kalman-consensus filter and the
PTZ value function of papers/002."""
