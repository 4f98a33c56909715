"""`mock://scene`: one camera of a textured scene (camnet.world.textured), the scene a network of uncalibrated
cameras is pointed at to find its vision graph and calibrate without a wand (docs/vision_graph.md, "The daemon").

The scene is `make_scene(kind, views, seed, width, height)`: the camera set belongs to the scene (a layout draws
every camera of it), so every daemon of one network names the same `kind`, `views`, `seed` and size and its own
`camera`. The frame at scenario time t (`t0 + k / fps`) is `render_view(scene, camera, noise_sigma=noise,
seed=round(t × 1000))`: the same view, grey made BGR, with sensor noise drawn by the capture time in milliseconds,
so one instant renders the same whatever the stream's start or frame rate (a daemon's image at an instant of the
shared clock is the same image at every run). The scene is static: frames are paced at `fps` (1 by default: the
graph brain takes one image) on the scenario clock.

`MockSceneCamera.camera` is the view's true camera model (PinholeCamera, with its distortion) and `T_world_cam`
its pose; `Frame.truth` is a `SceneTruth` with both. Rendering stays in camnet.world; this driver only paces it.
"""

from __future__ import annotations

import functools
import sys
from dataclasses import dataclass

import cv2
import numpy as np
from camnet.drivers.camera.base import Frame
from camnet.drivers.camera.mock import PacedMockCamera
from camnet.drivers.camera.url import MockSceneSettings

from camnet.errors import InputError
from camnet.geometry.camera import PinholeCamera


@dataclass(frozen=True)
class SceneTruth:
    """Ground truth of a frame: the view's camera model and pose (world metres, z up; docs/conventions.md)."""

    camera: PinholeCamera
    T_world_cam: np.ndarray  # (4, 4)


@functools.lru_cache(maxsize=4)
def scene_of(kind: str, views: int, seed: int, width: int, height: int):
    """The scene (cameras of one scene, e.g. daemons in one process, share it: drawing its layout takes seconds)."""
    from camnet.world.textured import make_scene

    return make_scene(kind, views, seed, width=width, height=height)


class MockSceneCamera(PacedMockCamera):
    def __init__(self, settings: MockSceneSettings, url: str = "") -> None:
        super().__init__()
        self.settings = s = settings
        self.url = url
        self.scene = scene_of(s.kind, s.views, s.seed, s.width, s.height)
        if not 0 <= s.camera < len(self.scene.views):
            raise InputError(f"camera {s.camera} is not in the scene: it has {len(self.scene.views)} cameras "
                             f"(0..{len(self.scene.views) - 1})", where=url or "mock://scene camera=")
        view = self.scene.views[s.camera]
        self.camera: PinholeCamera = view.camera
        self.T_world_cam = np.array(view.T_world_cam, dtype=float)
        self.fps = float(s.fps)
        count = sys.maxsize if s.frames is None else s.frames
        self._pace(count)

    @property
    def resolution(self) -> tuple[int, int]:
        return (self.camera.width, self.camera.height)

    def project(self, X_world: np.ndarray) -> np.ndarray:
        """(n, 2) distorted pixels of world points (the truth's projection; NaN behind the camera)."""
        from camnet.world.textured import project

        return project(self.scene, self.settings.camera, np.asarray(X_world, dtype=float))

    def render(self, k: int) -> np.ndarray:
        """Frame k: (H, W, 3) uint8 BGR."""
        return self.render_at(self.time_of(k))

    def render_at(self, t_s: float) -> np.ndarray:
        """The view at scenario time t_s (its noise drawn by the time in ms): (H, W, 3) uint8 BGR."""
        from camnet.world.textured import render_view

        key = int(round(t_s * 1e3)) & 0x7FFFFFFFFFFF
        grey = render_view(self.scene, self.settings.camera, noise_sigma=self.settings.noise, seed=key)
        return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)

    def read(self, timeout_s: float = 2.0) -> Frame | None:
        k = self._next_frame(timeout_s)
        if k is None:
            return None
        self._account(k)
        return Frame(self.render(k), int(round(self.time_of(k) * 1e9)), k, clock="scenario",
                     truth=SceneTruth(self.camera, self.T_world_cam.copy()))
