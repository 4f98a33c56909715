"""Multi-view frames: the own sighting of a capture with every neighbour's sighting of it, and what they give.

A capture waits in `pending` until the match window has passed (then it has all the sightings it will get); with
the own sighting and at least one neighbour's it enters the bounded, well-spread set (`local_ba.LocalFrames`,
`frames.capacity`). From those frames this part computes, and returns to the node, which decides:

* the **neighbourhood adjustment** (`adjust`): a bundle adjustment of the node's radio neighbourhood, the own
  camera the gauge, every neighbour with an edge free (started at the edge), the wand length exact; a frame seen
  by five cameras is triangulated once from all five, so each edge draws on the wand as every camera sees it;
* **resection** (`resect`): a pose for a node whose pairs give no edge into a reference its neighbours are posed
  in (PnP on the wand they triangulate), and its refinement (`refine`) with those neighbours held fixed;
* in the cluster approach, a head's **resection of a member** that has no edge yet (`resect_members`).

The one writer of the frames and of its own rate limits.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from camnet.geometry.camera import PinholeCamera
from camnet.node.base import Counters
from camnet.node.config import NodeConfig
from camnet.node.local_ba import (
    LocalBAFailure,
    LocalBAResult,
    LocalFrames,
    NeighbourhoodEdge,
    neighbourhood_edges,
    refine_own_pose,
    resect_own_pose,
)


@dataclass
class FramesState:
    pending: dict[tuple[int, int], dict[int, np.ndarray]] = field(default_factory=dict)  # (capture ms, wand)
    local: LocalFrames | None = None
    resect_t_s: float = -math.inf  # the last resection or refinement attempt
    adjust_t_s: float = -math.inf  # the last neighbourhood adjustment
    refine_stats: dict[str, float] = field(default_factory=dict)  # the last refinement (diagnostics)


@dataclass
class Adjustment:
    edges: dict[int, NeighbourhoodEdge]  # to each neighbour with enough frames, T_own_k
    between: dict[tuple[int, int], NeighbourhoodEdge]  # between two neighbours (a < b), when asked for
    sigma_px: float
    residual: dict  # the own camera's: rms_px, sightings, outliers (local_ba.neighbourhood_edges)


class MultiView:
    def __init__(self, node_id: int, cam: PinholeCamera, config: NodeConfig, rng: np.random.Generator,
                 counters: Counters, state: FramesState | None = None) -> None:
        self.node_id = node_id
        self.cam = cam
        self.config = config
        self.fc = config.frames
        self.rng = rng
        self.count = counters
        self.state = state or FramesState()
        # frames to give up last when the set is full ([(t_ms, views)] -> [bool]): the node's own in the factor
        # solve, which no other node counts (p2p: the census's; None: every frame alike)
        self.keep: Callable[[list[tuple[int, int]]], list[bool]] | None = None
        if self.state.local is None:
            self.state.local = LocalFrames(self.fc.capacity, (cam.width, cam.height))
        self.matured: list[tuple[int, np.ndarray, dict[int, np.ndarray]]] = []  # the last `mature`'s frames

    @property
    def local(self) -> LocalFrames:
        return self.state.local

    def __len__(self) -> int:
        return len(self.state.local)

    # -- collection -------------------------------------------------------------------------------------
    def add(self, t_ms: int, target: int, camera: int, uv: np.ndarray) -> None:
        """A sighting of capture t_ms of wand `target` by `camera` (this node or a neighbour); two wands seen at
        the same capture are two frames, never mixed."""
        self.state.pending.setdefault((t_ms, target), {})[camera] = uv

    def mature(self, horizon_ms: int) -> list[tuple[int, int]]:
        """Captures older than the horizon have every sighting they will get: those with the own sighting and a
        neighbour's join the set. Returns (capture ms, cameras that saw it) of the frames that joined."""
        joined = []
        self.matured = []
        for key in [key for key in self.state.pending if key[0] < horizon_ms]:
            t = key[0]
            d = self.state.pending.pop(key)
            own = d.pop(self.node_id, None)
            if own is not None and d:
                self.local.add(t, own, d, self.rng, self.keep)
                joined.append((t, 1 + len(d)))
                self.matured.append((t, own, d))
        return joined

    def forget(self, camera: int | None = None) -> None:
        """Drop a neighbour's sightings from the frames (a frame left with no neighbour goes), or with None every
        frame: the camera moved, and its sightings are of its pose before the move."""
        st = self.state
        prev = st.local
        st.local = LocalFrames(self.fc.capacity, (self.cam.width, self.cam.height))
        self.matured = []
        if camera is None:
            st.pending.clear()
        else:
            for d in st.pending.values():
                d.pop(camera, None)
            for t, u, d in zip(prev.t_ms, prev.own, prev.nbr, strict=True):
                rest = {k: v for k, v in d.items() if k != camera}
                if rest:
                    st.local.add(t, u, rest, self.rng)  # below capacity: no eviction, no draw
        st.local.total_seen = prev.total_seen  # a count of the frames seen, which new frames are judged against

    # -- the neighbourhood adjustment -----------------------------------------------------------------
    def adjustment_due(self, t_s: float) -> bool:
        return t_s - self.state.adjust_t_s >= self.fc.adjust_interval_s and len(self.local) >= self.fc.min_frames

    def adjust(self, t_s: float, starts: dict[int, np.ndarray], cams: dict[int, PinholeCamera],
               with_between: bool, held: bool = False) -> Adjustment | None:
        """The neighbourhood adjustment from the edges `starts` (T_own_k); None (counted) when it fails. With
        `held`, the poses stay at the edges and only the residual is of use (local_ba.neighbourhood_edges)."""
        self.state.adjust_t_s = t_s
        between = {} if with_between else None
        residual: dict = {}
        try:
            res, sigma = neighbourhood_edges(self.cam, self.local.own, self.local.nbr, cams, starts,
                                             self.config.wand_length_m, sigma_px=self.config.sigma_px,
                                             min_frames=self.fc.min_frames, between=between, residual=residual,
                                             held=held)
        except LocalBAFailure:
            self.count("nbhd_ba_failures")
            return None
        return Adjustment(res, between or {}, sigma, residual)

    def started(self, t_s: float) -> None:
        """An adjustment was due but had nothing to adjust: wait for the next interval."""
        self.state.adjust_t_s = t_s

    def resect_members(self, starts: dict[int, np.ndarray], exclude: set[int], cams: dict[int, PinholeCamera]
                       ) -> dict[int, np.ndarray]:
        """Cluster head: a member in the frames with no edge to this node and no pose in its reference (a camera
        whose pairs never pass the two-view gate; its receiver is off, so it cannot resect itself) enters the
        adjustment from a resection in this node's frame: PnP on the wand this node and its started members
        triangulate. Returns the starts with those members added."""
        members = sorted({k for d in self.local.nbr for k in d} & set(cams) - set(starts) - exclude)
        if not members:
            return starts
        out = dict(starts)
        T_world = {self.node_id: np.eye(4)} | starts
        seen_cams = {self.node_id: self.cam} | {k: cams[k] for k in starts}
        for k in members:
            uv_k, seen_by = [], []
            for u, d in zip(self.local.own, self.local.nbr, strict=True):
                if k in d:
                    others = {j: v for j, v in d.items() if j in starts} | {self.node_id: u}
                    if len(others) >= 2:
                        uv_k.append(d[k])
                        seen_by.append(others)
            if len(uv_k) < self.fc.min_frames:
                continue
            try:
                out[k] = resect_own_pose(cams[k], uv_k, seen_by, seen_cams, T_world)
            except LocalBAFailure:
                self.count("nbhd_resection_failures")
                continue
            self.count("nbhd_resected_members")
        return out

    # -- resection ------------------------------------------------------------------------------------
    def resection_due(self, t_s: float) -> bool:
        return t_s - self.state.resect_t_s >= self.fc.resection_interval_s

    def resect(self, t_s: float, cams: dict[int, PinholeCamera], T_world: dict[int, np.ndarray]
               ) -> np.ndarray | None:
        """A first own pose T_world_cam from the neighbours posed at T_world (PnP on the LEDs they triangulate);
        None when they share too few frames (not counted) or no pose fits (counted)."""
        own_uv, nbr_uv = self.local.frames_with(set(T_world))
        if len(own_uv) < self.fc.min_frames:
            return None
        try:
            return resect_own_pose(self.cam, own_uv, nbr_uv, cams, T_world)
        except LocalBAFailure:
            self.state.resect_t_s = t_s
            self.count("resection_failures")
            return None

    def refine(self, t_s: float, T_world_own: np.ndarray, cams: dict[int, PinholeCamera],
               T_world: dict[int, np.ndarray], covs: dict[int, np.ndarray]) -> LocalBAResult | bool | None:
        """The own pose adjusted with the neighbours posed at T_world held fixed: the result, False when it
        failed or was rejected (counted), None when it was not run (too few frames, or run too recently)."""
        if not self.resection_due(t_s):
            return None
        own_uv, nbr_uv = self.local.frames_with(set(T_world))
        if len(own_uv) < self.fc.min_frames:
            return None
        self.state.resect_t_s = t_s
        try:
            res = refine_own_pose(self.cam, T_world_own, own_uv, nbr_uv, cams, T_world, covs,
                                  self.config.wand_length_m, sigma_px=self.config.sigma_px)
        except (LocalBAFailure, np.linalg.LinAlgError):
            self.count("local_ba_failures")
            return False
        if not (res.rms_px < 3.0 * res.sigma_px and res.n_outlier_rows < 0.5 * (res.n_rows + res.n_outlier_rows)):
            self.count("local_ba_rejected")  # neighbours' poses that do not explain the frames
            return False
        self.count("local_ba")
        self.state.refine_stats = {"frames": res.n_frames, "rows": res.n_rows, "outlier_rows": res.n_outlier_rows,
                                   "sigma_px": res.sigma_px, "rms_px": res.rms_px}
        return res

    def n_measurements(self) -> int:
        return sum(len(d) for d in self.state.pending.values()) + self.local.n_measurements()
