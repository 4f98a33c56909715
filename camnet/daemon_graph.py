"""The daemon's graph part (docs/vision_graph.md, "The daemon"): the `[graph]` table, the camera's prior, the one
image of the round to the vision-graph brain (camnet/vision/graph_brain.py), and the brain's status section.

Glue only: the brain decides everything. Every daemon of a network takes its image at one instant of the shared
clock (`image_at_s`, or the first multiple of `image_grid_s` at least `settle_s` after its start), because the
brain's phases are timed from the image and a phase waits for the one before it at every node.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camnet.calib.features import CameraPrior, ClusterOptions
from camnet.errors import CamnetError, ConfigError
from camnet.geometry import so3
from camnet.geometry.camera import PinholeCamera
from camnet.vision.digest import DigestOptions
from camnet.vision.graph_brain import GraphBrain, GraphConfig, SceneImage

FOCAL = ("estimate", "known")
BP_VARIANTS = ("full", "diagonal")
_T_CAPTURE_TOLERANCE_S = 5e-4  # a frame stamped this close to the image instant is of it (stamps in ns, rounded)


@dataclass(frozen=True)
class GraphDaemonConfig:
    """The `[graph]` table of a daemon config (docs/vision_graph.md, "The daemon")."""

    image_at_s: float | None = None  # the image's instant on the shared clock (s); None: the grid rule below
    image_grid_s: float = 30.0  # without image_at_s: the first multiple of this on the shared clock ...
    settle_s: float = 5.0  # ... at least this long after the daemon's start (Zenoh links, liveliness)
    focal: str = "estimate"  # "estimate" (from fov_deg; principal point, distortion as the camera model's) | "known"
    fov_deg: float = 60.0  # the unknown focal length's start: horizontal field of view (deg)
    n_features: int = DigestOptions.n_features  # M
    n_dims: int = DigestOptions.n_dims  # K
    n_cells: int = DigestOptions.n_cells  # c
    edge_threshold: int = DigestOptions.edge_threshold  # τ
    matches_after_s: float = 2.0  # the phases' delays after the image (docs/vision_graph.md, "The daemon")
    cluster_after_s: float = 4.0
    bp_after_s: float = 15.0
    bp_period_s: float = GraphConfig.bp_period_s
    bp_rounds: int = GraphConfig.bp_rounds
    bp_variant: str = GraphConfig.bp_variant

    def validate(self, where: str) -> None:
        checks = [("image_grid_s", self.image_grid_s > 0), ("settle_s", self.settle_s >= 0),
                  ("focal", self.focal in FOCAL), ("fov_deg", 0 < self.fov_deg < 180),
                  ("matches_after_s", self.matches_after_s > 0),
                  ("cluster_after_s", self.cluster_after_s > self.matches_after_s),
                  ("bp_after_s", self.bp_after_s > self.cluster_after_s), ("bp_period_s", self.bp_period_s > 0),
                  ("bp_rounds", self.bp_rounds >= 1), ("bp_variant", self.bp_variant in BP_VARIANTS)]
        bad = [k for k, ok in checks if not ok]
        if bad:
            k = bad[0]
            hint = {"focal": f" (one of {', '.join(FOCAL)})", "bp_variant": f" (one of {', '.join(BP_VARIANTS)})",
                    "cluster_after_s": " (must be above graph.matches_after_s)",
                    "bp_after_s": " (must be above graph.cluster_after_s)"}.get(k, "")
            raise ConfigError(f"graph.{k} out of range: {getattr(self, k)!r}{hint}", where=where)
        try:
            self.digest_options()
        except CamnetError as e:  # DigestOptions' own checks (an InputError naming the option)
            raise ConfigError(f"[graph]: {e}", where=where) from None

    def digest_options(self) -> DigestOptions:
        return DigestOptions(n_features=self.n_features, n_dims=self.n_dims, n_cells=self.n_cells,
                             edge_threshold=self.edge_threshold)

    def brain_config(self) -> GraphConfig:
        return GraphConfig(digest=self.digest_options(), cluster=ClusterOptions(), fov_deg=self.fov_deg,
                           matches_after_s=self.matches_after_s, cluster_after_s=self.cluster_after_s,
                           bp_after_s=self.bp_after_s, bp_period_s=self.bp_period_s, bp_rounds=self.bp_rounds,
                           bp_variant=self.bp_variant)


def camera_prior(camera: PinholeCamera, config: GraphDaemonConfig) -> CameraPrior:
    """The camera as the graph brain starts from it: principal point and distortion as the camera model's; the
    focal length the model's (`focal = "known"`) or unknown from `fov_deg`."""
    if config.focal == "known":
        return CameraPrior.known(camera)
    return CameraPrior.from_fov(camera.width, camera.height, config.fov_deg,
                                principal_point_px=(camera.cx, camera.cy), dist=tuple(camera.dist))


class GraphPart:
    """The graph glue of one daemon: builds the brain, and gives it the first frame at the image instant."""

    def __init__(self, node_id: int, config: GraphDaemonConfig, camera: PinholeCamera, started_s: float) -> None:
        self.node_id = node_id
        self.cfg = config
        self.camera = camera
        self.prior = camera_prior(camera, config)
        self.brain_config = config.brain_config()
        if config.image_at_s is not None:
            self.image_at_s = float(config.image_at_s)
        else:
            g = config.image_grid_s
            self.image_at_s = math.ceil((started_s + config.settle_s) / g - 1e-9) * g

    def brain(self, saved: dict | None) -> GraphBrain:
        if saved is not None:
            return GraphBrain.restore(saved, self.prior, self.brain_config)
        return GraphBrain(self.node_id, self.prior, self.brain_config)

    def image(self, frame, t_capture_s: float, brain: GraphBrain) -> SceneImage | None:
        """The brain's event for the first frame captured at or after the image instant (one a round)."""
        if brain.t_image is not None or t_capture_s < self.image_at_s - _T_CAPTURE_TOLERANCE_S:
            return None
        return SceneImage(t_capture_s, frame.image)

    def status(self, brain: GraphBrain) -> dict:
        """The status reply's `graph` section (docs/vision_graph.md, "The daemon")."""
        st = brain.status()
        est = brain.estimate()
        estimate = None
        if est is not None:
            refined = est is not brain.initial
            cams = {}
            for k, c in enumerate(est.cameras):
                th = est.theta[k]
                R_world_cam = so3.exp(th[:3]).T
                cams[str(c)] = {"rotvec_world_camera_rad": so3.log(R_world_cam).tolist(),
                                "t_world_camera": np.asarray(th[3:6], float).tolist(), "f_px": float(th[6])}
            estimate = {"refined": bool(refined), "gauge": est.gauge, "cameras": cams}
        return {
            "phase": st.phase,
            "image_at_s": self.image_at_s,
            "t_image_s": brain.t_image,
            "focal": self.cfg.focal,
            "vision_neighbours": st.vision_neighbours,
            "edges_decided": brain.edges_decided(),
            "cluster": st.cluster,
            "rms_px": st.rms_px,
            "mean_px": st.mean_px,
            "cluster_solve_s": st.cluster_solve_s,
            "bp_neighbours": st.bp_neighbours,
            "bp_rounds": st.bp_rounds,
            "bp_diverged": st.bp_diverged,
            "estimate": estimate,
            "counters": dict(st.counters),
            "memory_bytes": st.memory_bytes,
        }
