"""Geometry core: SO(3)/SE(3), the pinhole camera with OpenCV distortion, triangulation."""

from camnet.geometry import se3, so3
from camnet.geometry.camera import PinholeCamera

__all__ = ["PinholeCamera", "se3", "so3"]
