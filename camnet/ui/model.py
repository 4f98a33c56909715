"""What the operator's page shows, made from the daemons' status replies (docs/ui.md).

`NetworkModel` is pure: it takes the snapshots `camnet.status.query_status` returns and the liveliness changes
the operator session hears, with the time of each, and keeps the latest reply of every node, when each last
answered, which are gone, and a short history of each camera's σ. `page_doc()` turns that into the one JSON
document the page draws: the table cells of `camnet calibrate status` (the same `table_cells`), the cameras'
frusta and 2σ position ellipsoids in the frame of the lowest reference, the radio and vision graphs, each
camera's wand coverage with the regions still to wave in, and the tracking top view when a node tracks.
Geometry is done here, not in the page, so it is tested with the rest of camnet.
"""

from __future__ import annotations

import math
import statistics
import threading
from collections import deque
from dataclasses import dataclass, field
from urllib.parse import parse_qs, urlsplit

import numpy as np

from camnet.status import PAGE_COLUMNS, guidance, table_cells

UI_FORMAT = "camnet.ui/1"
ELLIPSOID_SIGMAS = 2.0  # the position ellipsoids are 2σ (the camera centre is inside with probability 0.74)
FRUSTUM_DEPTH_FRACTION = 0.4  # a frustum reaches this fraction of the median distance to the nearest camera
HISTORY_SAMPLES = 600  # per camera: ten minutes at the default 1 s poll
UP, SILENT, GONE = "up", "silent", "gone"  # a node answers; holds a token but does not answer; went away


@dataclass
class NodeRecord:
    """One node as the operator has seen it: its latest reply and when each thing was last heard (operator's
    monotonic clock, seconds)."""

    status: dict | None = None
    cells: dict[str, str] | None = None  # its row of the status table, as last answered
    replied_s: float | None = None  # the last reply
    token: bool = False  # it holds a liveliness token
    token_lost_s: float | None = None  # its token went away (a DELETE)
    history: deque = field(default_factory=lambda: deque(maxlen=HISTORY_SAMPLES))  # (t_unix_s, σpos m, σrot °)


class NetworkModel:
    """The latest of every node of one network, thread-safe (the poller and Zenoh's liveliness callbacks write,
    the web server reads). Every change bumps `version`, which the server waits on to push the page."""

    def __init__(self, network: str, gone_after_s: float = 3.0, track_cameras: str | None = "ucr3") -> None:
        self.network = network
        self.gone_after_s = gone_after_s
        self.track_cameras = track_cameras
        self.nodes: dict[int, NodeRecord] = {}
        self.version = 0
        self.changed = threading.Condition()
        self.poll: dict = {"t_unix_s": None, "duration_ms": None, "errors": [], "polls": 0}
        self._prev_cells: dict[str, dict[str, str]] | None = None
        self._marked: set[tuple[str, str]] = set()
        self._track_specs: dict | None = None

    # -- writers ---------------------------------------------------------------------------------------
    def update(self, snapshot: dict, now_s: float, duration_s: float | None = None) -> None:
        """One poll's snapshot (query_status), its query sent at `now_s` (monotonic). The replies are stamped with
        the query's time, not the answer's: a reply that left a daemon just before it died must not outdate the
        liveliness DELETE heard while the query was still collecting."""
        from camnet.status import changed_cells

        cells = table_cells(snapshot, columns=PAGE_COLUMNS)
        with self.changed:
            for nid, s in snapshot["nodes"].items():
                rec = self.nodes.setdefault(int(nid), NodeRecord())
                rec.status, rec.replied_s, rec.token = s, now_s, True
                rec.cells = cells.get(str(nid))
                pose = s.get("pose")
                rec.history.append((snapshot["t_unix_s"], None if pose is None else pose["sigma_position_m"],
                                    None if pose is None else pose["sigma_rotation_deg"]))
            for nid in snapshot["silent"]:
                rec = self.nodes.setdefault(int(nid), NodeRecord())
                rec.token = True
            current = {str(n): r.cells for n, r in self.nodes.items()
                       if r.cells is not None and self._state(r, now_s) == UP}
            self._marked = changed_cells(self._prev_cells, current, columns=PAGE_COLUMNS)
            self._prev_cells = current
            self.poll = {"t_unix_s": snapshot["t_unix_s"], "duration_ms": None if duration_s is None
                         else duration_s * 1e3, "errors": list(snapshot.get("errors", [])),
                         "polls": self.poll["polls"] + 1}
            self._bump()

    def liveliness(self, node_id: int, present: bool, now_s: float) -> None:
        """A node's token appeared (PUT) or went away (DELETE): a killed daemon's goes ~30 ms after its death."""
        with self.changed:
            rec = self.nodes.setdefault(int(node_id), NodeRecord())
            rec.token = present
            rec.token_lost_s = None if present else now_s
            self._bump()

    def poll_failed(self, message: str) -> None:
        with self.changed:
            self.poll = {**self.poll, "errors": [message]}
            self._bump()

    def touch(self) -> None:
        """Wake the page without new data (a node may have gone by the clock alone)."""
        with self.changed:
            self._bump()

    def _bump(self) -> None:
        self.version += 1
        self.changed.notify_all()

    # -- state -----------------------------------------------------------------------------------------
    def _state(self, rec: NodeRecord, now_s: float) -> str:
        lost = rec.token_lost_s is not None and (rec.replied_s is None or rec.token_lost_s >= rec.replied_s)
        if lost:
            return GONE
        if rec.replied_s is None:
            return SILENT if rec.token else GONE
        if now_s - rec.replied_s > self.gone_after_s:
            return SILENT if rec.token else GONE
        return UP

    def states(self, now_s: float) -> dict[int, str]:
        with self.changed:
            return {n: self._state(r, now_s) for n, r in sorted(self.nodes.items())}

    # -- the page's document ---------------------------------------------------------------------------
    def page_doc(self, now_s: float, with_history: bool = False) -> dict:
        """Everything the page shows, as JSON-ready data. `with_history`: every camera's σ history (the page
        gets it once, when it connects, then one sample per update)."""
        with self.changed:
            recs = {n: r for n, r in sorted(self.nodes.items())}
            states = {n: self._state(r, now_s) for n, r in recs.items()}
            marked = set(self._marked)
            poll = dict(self.poll)
            version = self.version
            snapshot = {"network": self.network, "t_unix_s": poll["t_unix_s"],
                        "nodes": {n: r.status for n, r in recs.items() if r.status is not None and states[n] == UP},
                        "silent": [n for n, st in states.items() if st == SILENT], "errors": poll["errors"]}
            last = {n: r.status for n, r in recs.items() if r.status is not None}
            history = {n: list(r.history) for n, r in recs.items()} if with_history else None
            sample = {n: r.history[-1] for n, r in recs.items() if r.history and states[n] == UP}
            cells = {n: r.cells for n, r in recs.items()}
            ages = {n: None if r.replied_s is None else now_s - r.replied_s for n, r in recs.items()}
        calib = [n for n, s in last.items() if "calib" in s.get("brains", ["calib"])]
        doc = {
            "format": UI_FORMAT,
            "network": self.network,
            "version": version,
            "poll": poll,
            "gone_after_s": self.gone_after_s,
            "nodes": [{"id": n, "state": states[n], "replied_ago_s": ages[n],
                       "calibrates": n in calib, "tracks": bool(last.get(n, {}).get("tracking"))}
                      for n in recs],
            "table": {"columns": _default_headers(),
                      "rows": [{"id": n, "state": states[n], "cells": cells[n] or {},
                                "changed": sorted(col for (nid, col) in marked if nid == str(n))}
                               for n in calib + [n for n in recs if n not in last]]},
            "guidance": guidance(snapshot) if snapshot["nodes"] else [],
            "scene": scene(last, states),
            "graphs": graphs(last, states),
            "coverage": coverage(last, states),
            "tracking": self._tracking(last, states),
            "sample": {"t_unix_s": poll["t_unix_s"],
                       "sigma_position_m": {str(n): v[1] for n, v in sample.items()},
                       "sigma_rotation_deg": {str(n): v[2] for n, v in sample.items()}},
        }
        if history is not None:
            doc["history"] = {str(n): [list(h) for h in v] for n, v in history.items() if n in calib}
        return doc

    def _tracking(self, last: dict[int, dict], states: dict[int, str]) -> dict | None:
        trk = {n: s["tracking"] for n, s in last.items() if s.get("tracking")}
        if not trk:
            return None
        if self._track_specs is None and self.track_cameras:
            self._track_specs = _load_track_specs(self.track_cameras)
        return tracking_view(trk, {n: last[n] for n in trk}, states, self._track_specs or {})


def _default_headers() -> list[str]:
    return [c.header for c in PAGE_COLUMNS]


# ------------------------------------------------------------------------------------------------
# The 3-D network: frusta, ellipsoids, the reference
# ------------------------------------------------------------------------------------------------
def frustum_corners_m(R_world_camera: np.ndarray, t_world_camera: np.ndarray, intrinsics: dict,
                      depth_m: float) -> np.ndarray:
    """The camera centre and the image's four corners at `depth_m` in front of it, in the world: (5, 3), the
    centre first, corners clockwise from the top-left as the image shows them. Pixel (0, 0) is the centre of
    the top-left pixel, so the image's outer edge is at -0.5 and width - 0.5."""
    w, h = intrinsics["width"], intrinsics["height"]
    fx, fy, cx, cy = intrinsics["fx"], intrinsics["fy"], intrinsics["cx"], intrinsics["cy"]
    uv = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
    p_cam = np.column_stack([(uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy, np.ones(4)]) * depth_m
    R, t = np.asarray(R_world_camera, float), np.asarray(t_world_camera, float)
    return np.vstack([t, p_cam @ R.T + t])


def ellipsoid_axes_m(covariance: np.ndarray, sigmas: float = ELLIPSOID_SIGMAS) -> np.ndarray | None:
    """The `sigmas`-σ ellipsoid of the position block of a 6×6 pose covariance ([centre m, rotation rad], world
    axes): its semi-axes as the columns of a 3×3 matrix (a unit sphere's point p maps to centre + A p); None for
    a covariance that is not finite or is all zero (the reference camera's)."""
    P = np.asarray(covariance, float)[:3, :3]
    if not np.all(np.isfinite(P)) or not np.any(P):
        return None
    vals, vecs = np.linalg.eigh(0.5 * (P + P.T))
    return vecs * (sigmas * np.sqrt(np.clip(vals, 0.0, None)))


def scene(last: dict[int, dict], states: dict[int, str]) -> dict:
    """The cameras with a pose in the frame of the lowest reference any node holds (as `calibrate export`
    does): centre, frustum, 2σ ellipsoid; the others by the frame they are in, or as not placed."""
    posed = {n: s for n, s in last.items() if s.get("pose") is not None and s.get("intrinsics")}
    refs = sorted({int(s["pose"]["reference"]) for s in posed.values()})
    ref = refs[0] if refs else None
    in_ref = {n: s for n, s in posed.items() if s["pose"]["reference"] == ref}
    centres = {n: np.asarray(s["pose"]["t_world_camera"], float) for n, s in in_ref.items()}
    depth_m = _frustum_depth_m(centres, next((s.get("wand_length_m") for s in in_ref.values()), None))
    cams = []
    for n, s in in_ref.items():
        p = s["pose"]
        A = ellipsoid_axes_m(p["covariance"])
        cams.append({"id": n, "state": states.get(n, GONE), "reference": n == ref,
                     "centre_m": centres[n].tolist(),
                     "frustum_m": frustum_corners_m(np.asarray(p["R_world_camera"]), centres[n], s["intrinsics"],
                                                    depth_m).tolist(),
                     "ellipsoid_axes_m": None if A is None else A.tolist(),
                     "sigma_position_m": p["sigma_position_m"], "residual": _residual(s)})
    other = {}
    for n, s in posed.items():
        if n not in in_ref:
            other.setdefault(str(s["pose"]["reference"]), []).append(n)
    return {"reference": ref, "frustum_depth_m": depth_m, "ellipsoid_sigmas": ELLIPSOID_SIGMAS, "cameras": cams,
            "other_frames": other,
            "not_placed": [n for n, s in last.items() if n not in posed and "calib" in s.get("brains", ["calib"])]}


def _residual(s: dict) -> dict | None:
    """The status `residual` the hover shows: RMS px of the own sightings, their count, when (None: none yet)."""
    r = s.get("residual")
    if not r or r.get("rms_px") is None or not math.isfinite(r["rms_px"]):
        return None
    return {"rms_px": float(r["rms_px"]), "sightings": r.get("sightings"), "neighbours": r.get("neighbours")}


def _frustum_depth_m(centres: dict[int, np.ndarray], wand_length_m: float | None) -> float:
    if len(centres) >= 2:
        pts = np.array(list(centres.values()))
        d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
        np.fill_diagonal(d, np.inf)
        nearest = d.min(axis=1)
        med = float(np.median(nearest[np.isfinite(nearest)]))
        if med > 0:
            return FRUSTUM_DEPTH_FRACTION * med
    return float(wand_length_m) if wand_length_m else 0.5


# ------------------------------------------------------------------------------------------------
# The radio and vision graphs, the clusters
# ------------------------------------------------------------------------------------------------
def graphs(last: dict[int, dict], states: dict[int, str]) -> dict:
    """Nodes on a circle by id (a layout that does not move as edges come and go) with their role (the cluster
    approach's head/member/candidate/idle; p2p's reference/peer); radio edges: one-hop neighbours (either end
    lists the other); vision edges: the wand sightings two cameras share (`discovery.shared_slots`, the larger
    of the two ends' counts) or the correspondences of their pair, with whether the pair has a pose; clusters
    (the cluster approach): per wand and head the members answering that name it their head (status
    `clusters`), the head among them when it answers and says it heads that wand."""
    ids = sorted(n for n, s in last.items() if "calib" in s.get("brains", ["calib"]))
    k = max(len(ids), 1)
    layout = {n: [math.cos(2 * math.pi * i / k - math.pi / 2), math.sin(2 * math.pi * i / k - math.pi / 2)]
              for i, n in enumerate(ids)}
    radio: set[tuple[int, int]] = set()
    vision: dict[tuple[int, int], dict] = {}
    for n in ids:
        s = last[n]
        for m in s.get("neighbours") or []:
            if int(m) in layout and int(m) != n:
                radio.add((min(n, int(m)), max(n, int(m))))
        shared = ((s.get("discovery") or {}).get("shared_slots") or {})
        for m, v in shared.items():
            if int(m) in layout and int(m) != n and v > 0:
                e = vision.setdefault((min(n, int(m)), max(n, int(m))), {"shared": 0.0, "calibrated": False})
                e["shared"] = max(e["shared"], float(v))
        for m, p in (s.get("pairs") or {}).items():
            if int(m) not in layout or int(m) == n:
                continue
            if p.get("correspondences") or p.get("calibrated"):
                e = vision.setdefault((min(n, int(m)), max(n, int(m))), {"shared": 0.0, "calibrated": False})
                e["shared"] = max(e["shared"], float(p.get("correspondences") or 0))
                e["calibrated"] = e["calibrated"] or bool(p.get("calibrated"))
    return {"nodes": [{"id": n, "xy": layout[n], "state": states.get(n, GONE), "role": last[n].get("role"),
                       "calibrated": bool(last[n].get("calibrated"))} for n in ids],
            "radio": [list(e) for e in sorted(radio)],
            "vision": [{"a": a, "b": b, **v} for (a, b), v in sorted(vision.items())],
            "clusters": clusters(last, states, set(ids))}


def clusters(last: dict[int, dict], states: dict[int, str], ids: set[int]) -> list[dict]:
    """The clusters the answering nodes report, one per (wand, head): its members (nodes up whose status
    `clusters` names that head for that wand) and whether the head, up, confirms it (its own `clusters` names
    itself for the wand; a member hears a head's stepping down a beacon late). Heads or members not in the
    graph (tracking-only) are left out."""
    out: dict[tuple[int, int], dict] = {}
    for n in sorted(ids):
        if states.get(n) != UP:
            continue
        for wand, h in sorted((last[n].get("clusters") or {}).items(), key=lambda kv: int(kv[0])):
            h, wand = int(h), int(wand)
            if h not in ids:
                continue
            c = out.setdefault((wand, h), {"wand": wand, "head": h, "members": [], "confirmed": False})
            if h == n:
                c["confirmed"] = True
            else:
                c["members"].append(n)
    return [c for _, c in sorted(out.items()) if c["members"] or c["confirmed"]]


# ------------------------------------------------------------------------------------------------
# Each camera's image: where the wand has been, where to wave next
# ------------------------------------------------------------------------------------------------
def coverage(last: dict[int, dict], states: dict[int, str]) -> list[dict]:
    """Per calibrating camera: its image size, the coverage grid's counts (rows top to bottom), the fraction
    covered, and the named regions still empty with their cells (to outline on the image)."""
    from camnet.daemon import coverage_regions

    out = []
    for n, s in last.items():
        cov, intr = s.get("coverage"), s.get("intrinsics")
        if cov is None:
            continue
        counts = np.asarray(cov["counts"], int)
        rows, cols = counts.shape
        regions = {name: (r, c) for name, r, c in coverage_regions(rows, cols)}
        empty = [{"name": name, "rows": [regions[name][0].start, regions[name][0].stop],
                  "cols": [regions[name][1].start, regions[name][1].stop]}
                 for name in cov["empty"] if name in regions]
        out.append({"id": n, "state": states.get(n, GONE), "width_px": (intr or {}).get("width", cols),
                    "height_px": (intr or {}).get("height", rows), "counts": counts.tolist(),
                    "fraction": cov["fraction"], "empty": empty, "measurements": s.get("measurements", 0)})
    return out


# ------------------------------------------------------------------------------------------------
# Tracking: the top view
# ------------------------------------------------------------------------------------------------
def _load_track_specs(cameras: str) -> dict:
    """The tracking cameras' mounting (`tracking.cameras` of the daemons' configs): node id -> CameraSpec, or
    {} when they cannot be loaded (the top view then shows the targets without the fields of view)."""
    import logging

    from camnet.daemon_track import load_cameras
    from camnet.errors import CamnetError

    try:
        return load_cameras(cameras, "evi-d70", 640, 480)
    except CamnetError as e:
        logging.getLogger("camnet.ui").warning("tracking cameras %r: %s (top view without fields of view)",
                                               cameras, e)
        return {}


def _image_size_px(camera_url: str | None, spec) -> tuple[int, int]:
    """A camera's image size: its URL's width= and height= (mock://targets' defaults otherwise, 640×480),
    or its cameras file's."""
    q = parse_qs(urlsplit(camera_url or "").query)
    w = int(q["width"][0]) if "width" in q else spec.width_px
    h = int(q["height"][0]) if "height" in q else spec.height_px
    return w, h


def tracking_view(trk: dict[int, dict], last: dict[int, dict], states: dict[int, str], specs: dict) -> dict:
    """The floor seen from above: each tracking camera where its head stands with its field of view on the
    floor at the setting it last reached, and the targets as the lowest-id answering camera holds them (every
    camera holds the same after consensus) with their σ."""
    from camnet.tracking.ptz_model import PtzCameraModel
    from camnet.tracking.views import PtzSetting, TargetCamera

    cams = []
    for n, t in sorted(trk.items()):
        spec = specs.get(n)
        c = {"id": n, "state": states.get(n, GONE), "position_m": None, "footprint_m": None,
             "serving": t.get("serving"), "imaging": t.get("imaging"), "in_view": sorted(int(k) for k in
                                                                                     (t.get("in_view") or {}))}
        if spec is not None:
            w, h = _image_size_px(last[n].get("camera"), spec)
            model = PtzCameraModel(spec.T_world_base, w, h, lambda f: f)  # zoom is the focal length in pixels
            c["position_m"] = np.asarray(spec.T_world_base, float)[:3, 3].tolist()
            r = t.get("reached")
            if r is not None:
                s = PtzSetting(math.radians(r["pan_deg"]), math.radians(r["tilt_deg"]), r["focal_px"])
                c["footprint_m"] = np.round(TargetCamera(model).floor_footprint(s, far_m=20.0), 3).tolist()
        cams.append(c)
    up = [n for n in sorted(trk) if states.get(n) == UP] or sorted(trk)
    src = trk[up[0]]
    targets = [{"id": int(k), "x_m": v["x_m"], "y_m": v["y_m"], "vx_m_s": v["vx_m_s"], "vy_m_s": v["vy_m_s"],
                "sd_m": v["sd_m"]} for k, v in sorted((src.get("targets") or {}).items(), key=lambda kv: int(kv[0]))]
    floor = None
    pts = [c["position_m"][:2] for c in cams if c["position_m"] is not None] + [[t["x_m"], t["y_m"]]
                                                                                for t in targets]
    if pts:
        a = np.array(pts)
        floor = [[float(a[:, 0].min()), float(a[:, 0].max())], [float(a[:, 1].min()), float(a[:, 1].max())]]
    return {"source": up[0], "t_s": src.get("targets_t_s"), "cycle": src.get("cycle"), "cameras": cams,
            "targets": targets, "extent_m": floor,
            "median_sd_m": statistics.median([t["sd_m"] for t in targets]) if targets else None}
