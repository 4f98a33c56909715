"""Status: what a daemon answers on `camnet/<network>/<id>/status`, how the operator collects it, and the
operator's view with guidance on where to wave (docs/daemon.md, "Status").

The reply is JSON (format camnet.node_status/1). `query_status` gets every node's reply with
ConsolidationMode.NONE (the default consolidation merges and holds replies) and lists the nodes that hold a
liveliness token but did not answer.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

STATUS_FORMAT = "camnet.node_status/1"


# ------------------------------------------------------------------------------------------------
# Node side
# ------------------------------------------------------------------------------------------------
class PoseAge:
    """Seconds since the published pose last changed, as seen at each status refresh: the operator's sign that
    the network has folded in the wand's last passes (the cluster approach publishes a pose every 120 s, 60–180 s
    after the frames it draws on; docs/cluster_calibration.md)."""

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._since_s = math.nan

    def update(self, reference: int | None, T_world_cam: np.ndarray | None, now_s: float) -> float | None:
        if reference is None or T_world_cam is None:
            self._key = None
            return None
        key = (int(reference), np.asarray(T_world_cam, dtype=float).tobytes())
        if key != self._key:
            self._key, self._since_s = key, now_s
        return now_s - self._since_s


def node_status(d) -> dict:
    """The status of a running camnet.daemon.Daemon (called on the daemon's own thread): the body's figures, the
    calibration brain's pose, edges and counters when it hosts one (else those keys say nothing is calibrated),
    the tracker's targets and head when it hosts that, and the vision-graph brain's round when it hosts that
    (docs/daemon.md, "Status")."""
    now = d.clock.now_s()
    st = d.zenoh.stats
    lat = sorted(d.latencies_s)
    out = {
        "format": STATUS_FORMAT,
        "node": d.cfg.node_id,
        "network": d.cfg.network,
        "brains": sorted(d.brains),
        "alive": True,
        "t_s": now,
        "uptime_s": now - d._t_started,
        "starts": d.starts,
        "restored": d.restored_from is not None,
        "camera": d.camera_url,
        "end_of_stream": d.end_of_stream,
        "camera_link": None if d.camera_link is None else d.camera_link.status(),
        "clock": {"wall_step_s": d.clock.wall_step_s(), "steps": d.clock_steps},
        "present": sorted(d.zenoh.present()),
        "subscriptions": sorted(k for t in d.transports.values() for k in t.subscriptions()),
        "frames": d.frames,
        "traffic": {"bits_sent": st.bits_sent, "bits_received": st.bits_received,
                    "messages_sent": st.messages_sent, "messages_received": st.messages_received,
                    "energy_tx_j": st.energy_tx_j, "energy_rx_j": st.energy_rx_j,
                    "energy_j": st.energy_tx_j + st.energy_rx_j, "overhead_bytes": d.zenoh.overhead_bytes,
                    "by_kind_bits_sent": dict(st.by_kind_bits_sent), "duplicates_dropped": st.duplicates_dropped},
        "budget": d.budget.status(now),
        "latency_ms": {"n": len(lat), "median": _pct(lat, 50) * 1e3, "p99": _pct(lat, 99) * 1e3},
        "errors": d.errors,
        "brain_errors": dict(d.brain_errors),
        "last_error": d.last_error,
        "tracking": _tracking_status(d),
        "graph": None if d.graph is None or "graph" not in d.brains else d.graph.status(d.brains["graph"]),
    }
    out.update(_calibration_status(d, now) if d.node is not None else _NOT_CALIBRATING)
    return out


_NOT_CALIBRATING = {"approach": None, "wand_length_m": None, "role": None, "calibrated": False, "reference": None,
                    "pose": None, "pose_source": None, "solver": None, "pose_age_s": None, "intrinsics": None,
                    "neighbours": [], "discovery": None, "measurements": 0, "counters": {}, "pairs": {},
                    "pairs_lacking": [], "coverage": None, "memory_bytes": 0, "residual": None, "moved": None,
                    "cluster_head": None, "clusters": {}}


def _calibration_status(d, now: float) -> dict:
    from camnet.geometry import se3, so3

    cs = d.node.status()
    own = cs.pose
    pose = None
    if own is not None:
        T = own.T_world_cam
        cov = se3.cov_left_to_center_rot(T, own.cov)
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        pose = {
            "reference": own.reference,
            "R_world_camera": T[:3, :3].tolist(),
            "t_world_camera": T[:3, 3].tolist(),
            "q_world_camera": _quat(T[:3, :3]),
            "rotvec_world_camera_rad": so3.log(T[:3, :3]).tolist(),
            "covariance": cov.tolist(),
            "sigma_position_m": float(np.linalg.norm(sd[:3])),
            "sigma_rotation_deg": float(np.degrees(np.linalg.norm(sd[3:]))),
            "hops": int(own.hops),
        }
    nbrs = sorted(d.transport.neighbours())
    pairs = {}
    for k in nbrs:
        e = cs.edges.get(k)
        pairs[str(k)] = {"owner": bool(e is not None and e.owner) or (e is None and k > cs.node),
                         "correspondences": None if e is None else e.correspondences,
                         "calibrated": e is not None and e.calibrated,
                         "frames": None if e is None else e.frames}
    lacking = [int(k) for k, p in pairs.items() if not p["calibrated"]]
    cov = d.coverage
    return {
        "approach": cs.approach,
        "wand_length_m": cs.wand_length_m,
        "role": cs.role,
        "calibrated": own is not None,
        "reference": None if own is None else own.reference,
        "pose": pose,
        "pose_source": cs.pose_source or None,
        "solver": cs.solver,
        "pose_age_s": d.pose_age.update(None if own is None else own.reference,
                                        None if own is None else own.T_world_cam, now),
        "intrinsics": d.cam_model.to_dict(),
        "neighbours": nbrs,
        "discovery": None if d.discovery is None else {
            "neighbours": list(d.discovery.state.neighbours),
            "shared_slots": {str(k): round(v, 1) for k, v in sorted(d.discovery.state.scores.items())},
            "max_neighbours": d.discovery.config.max_neighbours},
        "measurements": d.detections,
        "counters": dict(cs.counters),
        "pairs": pairs,
        "pairs_lacking": lacking,
        "coverage": {"fraction": cov.fraction, "counts": cov.counts.tolist(), "empty": cov.empty_cells()},
        "memory_bytes": cs.memory_bytes,
        "residual": cs.residual,
        "moved": cs.moved,
        "cluster_head": member_head(cs.node, cs.cluster_heads),
        "clusters": {str(t): h for t, h in sorted(cs.cluster_heads.items())},
    }


def member_head(node: int, cluster_heads: dict[int, int]) -> int | None:
    """The head this node is a member of (the lowest id when it is a member of several clusters, one per wand);
    None when it is a member of none (a head, a candidate, idle, or p2p)."""
    heads = [h for h in cluster_heads.values() if h != node]
    return min(heads) if heads else None


def _tracking_status(d) -> dict | None:
    """The tracker's targets (world x, y, velocity, σ), its turn token and counters, and the head: what it was
    last commanded and what it had reached at the last image."""
    if d.tracking is None or "track" not in d.brains:
        return None
    brain = d.brains["track"]
    ts = brain.status().to_json()
    return {**d.tracking.status(), **d.tracking.serving(brain.tracks), "cycle": ts["cycle"], "peers": ts["peers"],
            "targets": ts["tracks"], "targets_t_s": ts["cycle"] * d.tracking.cfg.image_period_s,
            "setting": ts["setting"], "token": ts["token"], "counters": ts["counters"]}


def _pct(v: list, p: float) -> float:
    return float(np.percentile(v, p)) if v else math.nan


def _quat(R: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return (q if q[0] >= 0 else -q).tolist()


# ------------------------------------------------------------------------------------------------
# Operator side
# ------------------------------------------------------------------------------------------------
def operator_session(connect: list[str] | None, zenoh_config_file: str | None = None, mode: str = "client"):
    from camnet.errors import InputError
    from camnet.transport.zenoh_transport import open_session, zenoh_config

    if not connect and not zenoh_config_file:
        raise InputError("give --connect ENDPOINT (any daemon or router of the network, e.g. tcp/192.0.2.10:7447) "
                         "or --zenoh-config FILE: camnet does not scout by multicast", where="--connect")
    cfg = zenoh_config(config_file=zenoh_config_file, mode=mode if connect or zenoh_config_file else "peer",
                       connect=connect, where="--connect")
    return open_session(cfg, where="--connect")


def query_status(session, network: str, timeout_s: float = 2.0) -> dict:
    """{"nodes": {id: status}, "silent": [ids alive but not answering], "errors": [...]}"""
    import zenoh

    from camnet.transport.zenoh_transport import KeySpace

    keys = KeySpace(network)
    nodes: dict[int, dict] = {}
    errors = []
    for r in session.get(keys.status("*"), timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE):
        if r.ok is not None:
            try:
                d = json.loads(r.ok.payload.to_bytes())
                nodes[int(d["node"])] = d
            except (ValueError, KeyError, TypeError) as e:
                errors.append(f"{r.ok.key_expr}: unreadable status ({e})")
        else:
            errors.append(r.err.payload.to_string())
    alive = set()
    for r in session.liveliness().get(keys.alive("*"), timeout=timeout_s):
        if r.ok is not None:
            tail = str(r.ok.key_expr).rsplit("/", 1)[-1]
            if tail.isdigit():
                alive.add(int(tail))
    silent = sorted(alive - set(nodes))
    return {"network": network, "t_unix_s": time.time(), "nodes": {k: nodes[k] for k in sorted(nodes)},
            "silent": silent, "errors": errors}


def network_calibrated(snapshot: dict, expected: int | None = None) -> bool:
    """Every answering node (at least `expected`) holds a pose in one frame, whose reference camera answers too
    (docs/p2p.md, step 7: the lowest id among the cameras calibrated before the frame settled)."""
    nodes = snapshot["nodes"]
    if not nodes or (expected is not None and len(nodes) < expected):
        return False
    refs = {s["reference"] for s in nodes.values()}
    if len(refs) != 1:
        return False
    (ref,) = refs
    return ref in nodes and all(s["calibrated"] for n, s in nodes.items() if n != ref)


def network_reference(snapshot: dict) -> int | None:
    """The reference camera of the frame every answering node is in (None: they are not in one frame)."""
    refs = {s["reference"] for s in snapshot["nodes"].values()}
    return next(iter(refs)) if len(refs) == 1 else None


def guidance(snapshot: dict) -> list[str]:
    """Where to wave next: cameras whose image is poorly covered, neighbour pairs without enough correspondences."""
    out = []
    for nid, s in snapshot["nodes"].items():
        if s.get("end_of_stream"):
            continue
        cov = s["coverage"]
        if cov is not None and cov["fraction"] < 0.6 and cov["empty"]:  # (None: the node does not calibrate)
            out.append(f"camera {nid}: {cov['fraction']:.0%} of its image covered; wave towards its "
                       f"{', '.join(cov['empty'][:4])}")
        lacking = s.get("pairs_lacking") or []
        own_lacking = [k for k in lacking if s["pairs"].get(str(k), {}).get("owner")]
        if own_lacking:
            counts = ", ".join(f"{k} ({s['pairs'][str(k)]['correspondences'] or 0} frames)" for k in own_lacking)
            out.append(f"camera {nid}: no pose yet with {counts}: wave where both see it")
    return out


# --- the calibration table: one row per node, the cells as text first (the watch diff compares text) ----------
@dataclass(frozen=True)
class Column:
    """A column of `camnet calibrate status`: its header, a node's cell text (``cell(node_id, status)``), its
    width in the default view (the change mark included; None: as wide as its cells), the text of a silent node's
    cell, and which change `--watch` marks: ``any`` difference of the text, a ``drop`` of its first number (the
    cell counts up by itself: a new pose resets the age, a restart the counters) or a change of its ``words``
    (the digits ignored)."""

    header: str
    cell: Callable[[str, dict], str]
    width: int | None = None
    silent: str = ""
    marks: str = "any"


CHANGE_MARK = "*"  # after a changed cell's text: readable without colour (the cell is also shown reversed)


def _pose(s: dict, key: str, fmt) -> str:
    p = s.get("pose")
    return "-" if p is None else fmt(p[key])


def _age(s: dict) -> str:
    age = s.get("pose_age_s")  # (absent from the replies of daemons that do not count it)
    return "-" if age is None else f"{age:.0f}"


def _pairs(s: dict) -> str:
    pairs = s.get("pairs", {})
    return f"{sum(1 for v in pairs.values() if v['calibrated'])}/{len(pairs)}"


def _budget_long(s: dict) -> str:
    b = s["budget"]
    if not b.get("enabled"):
        return "-"
    return (f"{b['spent_j'] * 1e3:.1f} of {b['allowed_j'] * 1e3:.1f} mJ"
            f"{', limiting' if b.get('limiting') else ''}{'' if b.get('within') else ', OVER'}")


def _energy_short(s: dict) -> str:
    """With a budget the share of it spent (`lim`: it is limiting the node, `OVER`: spent more than allowed),
    else the energy spent."""
    b = s["budget"]
    if not b.get("enabled"):
        return f"{s['traffic']['energy_j'] * 1e3:.1f} mJ"
    pct = 100.0 * b["spent_j"] / b["allowed_j"] if b["allowed_j"] > 0 else math.inf
    flag = "" if b.get("within") else " OVER"
    flag = flag or (" lim" if b.get("limiting") else "")
    return f"{pct:.0f}%{flag}"


_UTC_STAMP = re.compile(r"^\d{4}-\d\d-\d\dT(\d\d:\d\d:\d\d)Z ")


def _error_short(s: dict) -> str:
    """The last error with its UTC time of day only (the date is in --wide and --json)."""
    e = s.get("last_error") or ""
    return _UTC_STAMP.sub(r"\1 ", e)


def _tx_rx(s: dict) -> str:
    tr = s["traffic"]
    return f"{tr['bits_sent'] / 1e3:.0f}/{tr['bits_received'] / 1e3:.0f}"


def _residual(s: dict) -> str:
    """The own sightings' RMS residual (px): three significant digits up to 100 px."""
    r = s.get("residual")  # (absent from the replies of daemons that do not report it)
    v = None if r is None else r.get("rms_px")
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.2f}" if v < 10 else f"{v:.1f}" if v < 100 else f"{v:.0f}"


def _ref(s: dict) -> str:
    return "-" if s["reference"] is None else str(s["reference"])


WIDE_COLUMNS = (
    Column("node", lambda n, s: n),
    Column("alive", lambda n, s: "yes", silent="yes"),
    Column("role", lambda n, s: s["role"] or "-", silent="?"),
    Column("calib", lambda n, s: "yes" if s["calibrated"] else "no", silent="?"),
    Column("ref", lambda n, s: _ref(s)),
    Column("position m", lambda n, s: _pose(s, "t_world_camera", lambda v: " ".join(f"{x:+.2f}" for x in v))),
    Column("rotvec °", lambda n, s: _pose(s, "rotvec_world_camera_rad",
                                          lambda v: " ".join(f"{math.degrees(x):+.0f}" for x in v))),
    Column("σpos mm", lambda n, s: _pose(s, "sigma_position_m", lambda v: f"{v * 1e3:.1f}")),
    Column("σrot °", lambda n, s: _pose(s, "sigma_rotation_deg", lambda v: f"{v:.2f}")),
    Column("resid px", lambda n, s: _residual(s)),
    Column("pose age s", lambda n, s: _age(s), marks="drop"),
    Column("nbrs", lambda n, s: ",".join(str(k) for k in s["neighbours"])),
    Column("meas", lambda n, s: str(s["measurements"]), marks="drop"),
    Column("pairs", lambda n, s: _pairs(s)),
    Column("tx/rx kbit", lambda n, s: _tx_rx(s), marks="drop"),
    Column("mJ", lambda n, s: f"{s['traffic']['energy_j'] * 1e3:.1f}", marks="drop"),
    Column("budget", lambda n, s: _budget_long(s), marks="words"),
    Column("last error", lambda n, s: s.get("last_error") or "", silent="no status reply"),
)
# The default view, within 100 characters (docs/daemon.md, "The operator's view"): calibrated and in whose frame,
# how well (σ), whether the pose has settled (its age), the pairs, the wand seen (meas), the radio's cost, errors.
DEFAULT_COLUMNS = (
    Column("node", lambda n, s: n, 5),
    Column("calib", lambda n, s: "yes" if s["calibrated"] else "no", 5, silent="?"),
    Column("ref", lambda n, s: _ref(s), 4),
    Column("σpos mm", lambda n, s: _pose(s, "sigma_position_m", lambda v: f"{v * 1e3:.1f}"), 7),
    Column("σrot °", lambda n, s: _pose(s, "sigma_rotation_deg", lambda v: f"{v:.2f}"), 6),
    Column("age s", lambda n, s: _age(s), 6, marks="drop"),
    Column("pairs", lambda n, s: _pairs(s), 6),
    Column("meas", lambda n, s: str(s["measurements"]), 7, marks="drop"),
    Column("energy", lambda n, s: _energy_short(s), 10, marks="words"),
    Column("last error (UTC)", lambda n, s: _error_short(s), 26, silent="no status reply"),
)
DEFAULT_WIDTH = 100  # characters per line of the default table
# `camnet ui`'s cameras table: the default's columns and the residual (a browser has the width a terminal lacks)
RESIDUAL_COLUMN = next(c for c in WIDE_COLUMNS if c.header == "resid px")
PAGE_COLUMNS = (*DEFAULT_COLUMNS[:5], RESIDUAL_COLUMN, *DEFAULT_COLUMNS[5:])


def table_cells(snapshot: dict, wide: bool = False, columns: tuple[Column, ...] | None = None
                ) -> dict[str, dict[str, str]]:
    """The table as text: node id -> column header -> cell, nodes in the snapshot's order, silent nodes last.
    Tracking-only nodes are left out (`camnet track status` shows them). `columns` (e.g. PAGE_COLUMNS) instead of
    the default's or the wide table's."""
    cols = columns or (WIDE_COLUMNS if wide else DEFAULT_COLUMNS)
    rows: dict[str, dict[str, str]] = {}
    for nid, s in snapshot["nodes"].items():
        if "calib" not in s.get("brains", ["calib"]):
            continue
        rows[str(nid)] = {c.header: c.cell(str(nid), s) for c in cols}
    for nid in snapshot["silent"]:
        rows[str(nid)] = {c.header: str(nid) if c.header == "node" else c.silent for c in cols}
    return rows


def _first_number(text: str) -> float | None:
    m = re.search(r"[-+]?\d+(?:\.\d+)?", text)
    return None if m is None else float(m.group())


def changed_cells(previous: dict[str, dict[str, str]] | None, current: dict[str, dict[str, str]],
                  wide: bool = False, columns: tuple[Column, ...] | None = None) -> set[tuple[str, str]]:
    """(node, column) of each cell of `current` that changed since `previous`, by each column's rule; every cell of
    a node that `previous` lacks; nothing on the first refresh (`previous` None)."""
    if previous is None:
        return set()
    rule = {c.header: c.marks for c in (columns or (WIDE_COLUMNS if wide else DEFAULT_COLUMNS))}
    out = set()
    for nid, row in current.items():
        old = previous.get(nid)
        for col, text in row.items():
            if old is None:
                out.add((nid, col))
                continue
            was = old.get(col, "")
            if rule.get(col, "any") == "drop":
                a, b = _first_number(was), _first_number(text)
                hit = (a is None) != (b is None) or (a is not None and b is not None and b < a)
            elif rule.get(col) == "words":
                hit = re.sub(r"[\d.]+", "", was) != re.sub(r"[\d.]+", "", text)
            else:
                hit = was != text
            if hit:
                out.add((nid, col))
    return out


def render_table(snapshot: dict, *, wide: bool = False, changed: set[tuple[str, str]] | None = None,
                 cells: dict[str, dict[str, str]] | None = None) -> object:
    """A rich Table, one row per node: the default columns within 100 characters, or every column (`wide`);
    cells in `changed` get the change mark."""
    from rich import box
    from rich.table import Table
    from rich.text import Text

    cols = WIDE_COLUMNS if wide else DEFAULT_COLUMNS
    rows = table_cells(snapshot, wide) if cells is None else cells
    changed = changed or set()
    title = f"camnet network {snapshot['network']!r}: {len(snapshot['nodes'])} node(s) answering"
    if wide:
        t = Table(title=title, title_justify="left")
        for c in cols:
            t.add_column(c.header, overflow="fold")
    else:  # fixed widths: a refresh does not move the columns; long cells end in "…" rather than wrap
        t = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False,
                  padding=(0, 1), collapse_padding=True)
        for c in cols:
            t.add_column(c.header, width=c.width, no_wrap=True, overflow="ellipsis")
    for nid, row in rows.items():
        cells = []
        for c in cols:
            text = row[c.header]
            if c.width is not None and len(text) > c.width - len(CHANGE_MARK):  # cut here: the mark must show
                text = text[:c.width - len(CHANGE_MARK) - 1] + "…"
            cells.append(Text(text + CHANGE_MARK, style="reverse") if (nid, c.header) in changed else Text(text))
        t.add_row(*cells)
    return t


def render_track_tables(snapshot: dict) -> list:
    """Rich Tables of the tracking nodes: one row per camera (its head reached and commanded, what it serves),
    and one per target as the lowest-id camera holds it (every camera holds the same after consensus)."""
    from rich.table import Table

    nodes = {nid: s for nid, s in snapshot["nodes"].items() if s.get("tracking")}
    cams = Table(title=f"tracking network {snapshot['network']!r}: {len(nodes)} camera(s) answering",
                 title_justify="left")
    for col in ("node", "image", "reached pan/tilt °, f px", "commanded", "serving", "in view (px)", "turn token",
                "head errors", "last error"):
        cams.add_column(col, overflow="fold")

    def setting(x):
        return "-" if x is None else f"{x['pan_deg']:+.1f} {x['tilt_deg']:+.1f}, {x['focal_px']:.0f}"

    for nid, s in sorted(nodes.items(), key=lambda kv: int(kv[0])):
        tr = s["tracking"]
        tok = tr.get("token")
        serving = tr["serving"] if tr.get("imaging") is None else f"imaging {tr['imaging']:#x}"
        cams.add_row(str(nid), str(tr["cycle"]), setting(tr["reached"]), setting(tr["commanded"]), serving,
                     " ".join(f"{int(k):#x}:{v:.0f}" for k, v in tr["in_view"].items()) or "-",
                     "-" if tok is None else f"#{tok['seq']} next {tok['next']}", str(tr["head_errors"]),
                     s.get("last_error") or "")
    targets = Table(title="targets", title_justify="left")
    for col in ("track", "x m", "y m", "vx m/s", "vy m/s", "σ m"):
        targets.add_column(col)
    if nodes:
        first = min(nodes, key=int)
        for tid, t in sorted(nodes[first]["tracking"]["targets"].items(), key=lambda kv: int(kv[0])):
            targets.add_row(f"{int(tid):#x}", f"{t['x_m']:.2f}", f"{t['y_m']:.2f}", f"{t['vx_m_s']:+.2f}",
                            f"{t['vy_m_s']:+.2f}", f"{t['sd_m']:.2f}")
    return [cams, targets]


def graph_rows(snapshot: dict) -> list[list[str]]:
    """`camnet graph status`'s table as text: one row per vision-graph node (its round's phase, the edges it
    decided, its vision neighbours, its cluster and the solve's mean reprojection, BP, what came too late and the
    last error), nodes by id."""
    rows = []
    for nid, s in sorted(snapshot["nodes"].items(), key=lambda kv: int(kv[0])):
        g = s.get("graph")
        if not g:
            continue
        est = g.get("estimate")
        late = sum(v for k, v in (g.get("counters") or {}).items() if k.startswith("late_"))
        refused = [k for k in ("cluster_implausible", "no_cluster", "cluster_failed") if g["counters"].get(k)]
        cluster = ",".join(str(c) for c in g["cluster"]) or ("-" if not refused else refused[0])
        rows.append([str(nid), g["phase"], f"{g['image_at_s']:.0f}",
                     ",".join(str(k) for k in g["edges_decided"]) or "-",
                     ",".join(str(k) for k in g["vision_neighbours"]) or "-", cluster,
                     "-" if g["mean_px"] is None else f"{g['mean_px']:.2f}",
                     "-" if est is None else ("refined" if est["refined"] else "own"),
                     f"{g['bp_rounds']}{' diverged' if g['bp_diverged'] else ''}", str(late),
                     s.get("last_error") or ""])
    return rows


GRAPH_COLUMNS = ("node", "phase", "image at s", "edges decided", "vision nbrs", "cluster", "mean px", "estimate",
                 "BP rounds", "late msgs", "last error")


def render_graph_table(snapshot: dict) -> list:
    """Rich renderables of `camnet graph status`: the vision-graph nodes' table (`graph_rows`)."""
    from rich.table import Table

    rows = graph_rows(snapshot)
    t = Table(title=f"vision-graph network {snapshot['network']!r}: {len(rows)} camera(s) answering",
              title_justify="left")
    for col in GRAPH_COLUMNS:
        t.add_column(col, overflow="fold")
    for r in rows:
        t.add_row(*r)
    return [t]


def calibration_view(snapshot: dict, *, wide: bool = False, changed: set[tuple[str, str]] | None = None,
                     cells: dict[str, dict[str, str]] | None = None, legend: str | None = None) -> list:
    """`camnet calibrate status`'s renderables: the table, where to wave next, the query's errors."""
    from rich.text import Text

    out = [render_table(snapshot, wide=wide, changed=changed, cells=cells)]
    if legend:
        out.append(Text(legend, style="dim"))
    g = guidance(snapshot)
    if g:
        out.append(Text("Where to wave next:", style="bold"))
        out += [Text(f"  • {line}") for line in g]
    out += [Text(str(e), style="yellow") for e in snapshot.get("errors", [])]
    return out


class WatchView:
    """`camnet calibrate status --watch`: each refresh's view, with the cells that changed since the previous
    refresh marked (`changed_cells`) and the nodes that went away named."""

    def __init__(self, wide: bool = False) -> None:
        self.wide = wide
        self._cells: dict[str, dict[str, str]] | None = None
        self._t_unix_s: float | None = None

    def __call__(self, snapshot: dict) -> list:
        cells = table_cells(snapshot, self.wide)
        changed = changed_cells(self._cells, cells, self.wide)
        gone = [] if self._cells is None else [n for n in self._cells if n not in cells]
        t = snapshot.get("t_unix_s")
        if self._cells is None:
            legend = f"{CHANGE_MARK} will mark the cells that change from one refresh to the next"
        else:
            ago = "" if t is None or self._t_unix_s is None else f", {t - self._t_unix_s:.0f} s ago"
            legend = (f"{CHANGE_MARK} marks {len(changed)} cell(s) changed since the previous refresh{ago}"
                      + (f"; gone since then: node(s) {', '.join(gone)}" if gone else ""))
        self._cells, self._t_unix_s = cells, t
        return calibration_view(snapshot, wide=self.wide, changed=changed, cells=cells, legend=legend)
