"""Tracking with PTZ cameras (papers/002): the PTZ camera model, target motion and measurements, the consensus
filter, the value of camera settings and the cameras' turns at choosing them (docs/tracking.md)."""
