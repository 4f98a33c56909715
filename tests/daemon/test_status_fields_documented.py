"""docs/daemon.md's status table names every key of a status reply, and nothing else: real replies of in-process
daemons (a calibration daemon without and with a radio budget, a tracking daemon, a vision-graph daemon resuming
a round's results; mock cameras off the clock, a Zenoh router on 127.0.0.1), flattened to dotted names, against the
table's names; the keys the table marks "only with a budget" are exactly the ones a budget adds; every top-level key
is in every reply."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

from camnet.budget import Budget, BudgetConfig
from camnet.cli_daemon import free_ports
from camnet.daemon import Daemon, _jsonable, daemon_config_from_dict
from camnet.node.base import EdgeStatus, PoseEstimate
from camnet.tracking.tracker import TrackStatus
from camnet.transport.zenoh_transport import open_session, zenoh_config

DOC = Path(__file__).resolve().parents[2] / "docs" / "daemon.md"
# maps of names or ids to numbers: their keys are data, not fields
OPAQUE = {"counters", "brain_errors", "traffic.by_kind_bits_sent", "discovery.shared_slots", "tracking.in_view",
          "tracking.counters", "clusters", "graph.counters"}
# maps of ids to objects: the objects' keys are fields
BY_ID = {"pairs": "<id>", "tracking.targets": "<track>", "graph.estimate.cameras": "<id>"}


def documented() -> tuple[set[str], set[str]]:
    """The names in the first column of the Status section's table, and those whose row says "only with a
    budget"."""
    text = DOC.read_text()
    section = text[text.index("## Status ("):]
    section = section[:section.index("\n### ")]
    names, budget_only = set(), set()
    for line in section.splitlines():
        if not line.startswith("| `"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        keys = set(re.findall(r"`([^`]+)`", cells[0]))
        names |= keys
        if cells[1].startswith("only with a budget"):
            budget_only |= keys
    return names, budget_only


def flat(d: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in d.items():
        name = prefix + k
        out.add(name)
        if not isinstance(v, dict) or name in OPAQUE:
            continue
        if name in BY_ID:
            for entry in v.values():
                out |= flat(entry, f"{name}.{BY_ID[name]}.")
        else:
            out |= flat(v, name + ".")
    return out


def _reply(d: Daemon) -> dict:
    return json.loads(json.dumps(_jsonable(d.status())))


def _run(raw: dict, frames: int) -> Daemon:
    session = open_session(zenoh_config(mode="router", listen=[f"tcp/127.0.0.1:{free_ports(1)[0]}"]))
    d = Daemon(daemon_config_from_dict(raw), session=session)
    d.run(max_frames=frames, install_signals=False)  # closes the session at its end
    return d


@pytest.fixture(scope="module")
def replies(tmp_path_factory) -> dict[str, dict]:
    tmp = tmp_path_factory.mktemp("status")
    url = "mock://wand?scenario=ring6&camera=0&seed=0&width=320&height=240&t0=0.0&realtime=0"
    d = _run({"node": {"id": 0, "camera": url, "network": "docs", "state_dir": str(tmp / "calib"),
                       "log_observations": False}, "calibration": {"wand_length_m": 0.6}}, 30)
    # a pose and a neighbour's edge, as a calibrated node reports them (one daemon alone holds neither)
    brain, real = d.node, d.node.status
    pose = PoseEstimate(0, np.eye(4), np.eye(6) * 1e-6, hops=0)
    # (and a residual and a cluster membership, which need neighbours and the cluster approach)
    residual = {"rms_px": 0.31, "sightings": 120, "outliers": 1, "neighbours": 1, "t_s": 12.0, "taken": True}
    brain.status = lambda: dataclasses.replace(real(), pose=pose, edges={1: EdgeStatus(True, 40, True, 40)},
                                               residual=residual, cluster_heads={7: 1})
    d.transports["calib"].neighbours = lambda: {1}
    out = {"calib": _reply(d)}
    d.budget = Budget(BudgetConfig(energy_j_per_hour=1.0), d.clock.now_s())
    out["calib_budget"] = _reply(d)
    turl = "mock://targets?room=ucr3&camera=0&targets=1&seed=0&fps=2&profile=evi-d70&t0=0.0&realtime=0"
    t = _run({"node": {"id": 0, "camera": turl, "network": "docs", "state_dir": str(tmp / "track"),
                       "brains": ["track"]}, "tracking": {"cameras": "ucr3", "head": "viscaemu://evi-d70"}}, 4)
    tracker, treal = t.brains["track"], t.brains["track"].status
    tracker.status = lambda: dataclasses.replace(treal(), tracks={65536: TrackStatus(3.0, 4.0, 1.0, 0.0, 0.2)})
    out["track"] = _reply(t)
    # a vision-graph daemon whose brain resumes a round's results (one daemon alone finds no cluster)
    from camnet.calib.features import CameraPrior
    from camnet.daemon import STATE_FORMAT
    from camnet.state import to_json
    from camnet.vision.cluster_types import ClusterEstimate
    from camnet.vision.graph_brain import GraphBrain, GraphState

    est = ClusterEstimate(0, (0, 1, 2), np.c_[np.zeros((3, 6)), np.full(3, 300.0)], np.eye(21), np.zeros((4, 3)),
                          0.2, "owner-origin")
    snap = to_json(GraphState(0, "done", 0.0, [1, 2], [1, 2], {}, est, None, 0.15, 0, [], False, 0.5))
    assert GraphBrain.restore(snap, CameraPrior.from_fov(320, 240, 60.0)).estimate() is not None
    (tmp / "graph").mkdir()
    (tmp / "graph" / "state.json").write_text(json.dumps({"format": STATE_FORMAT, "node_id": 0, "starts": 1,
                                                          "brains": {"graph": snap}}))
    gurl = "mock://scene?kind=building&views=3&camera=0&seed=0&width=160&height=120&t0=0.0&realtime=0"
    out["graph"] = _reply(_run({"node": {"id": 0, "camera": gurl, "network": "docs", "state_dir": str(tmp / "graph"),
                                         "brains": ["graph"]}, "graph": {"image_at_s": 0.0}}, 2))
    return out


def test_every_status_key_is_documented_and_every_documented_key_is_in_a_reply(replies):
    names, _ = documented()
    keys = {k: flat(r) for k, r in replies.items()}
    for kind, ks in keys.items():
        assert not ks - names, f"{kind} reply: keys missing from docs/daemon.md's status table: {sorted(ks - names)}"
    seen = set().union(*keys.values())
    assert not names - seen, f"documented but in no reply: {sorted(names - seen)}"
    top = {n for n in names if "." not in n}
    for kind, ks in keys.items():
        assert top <= ks, f"{kind} reply lacks top-level keys {sorted(top - ks)}"


def test_the_budget_keys_documented_as_conditional_are_the_ones_a_budget_adds(replies):
    _, budget_only = documented()
    without = flat(replies["calib"]["budget"], "budget.")
    with_budget = flat(replies["calib_budget"]["budget"], "budget.")
    assert budget_only == with_budget - without and not budget_only & without
    assert replies["calib"]["budget"]["enabled"] is False and replies["calib_budget"]["budget"]["enabled"] is True
