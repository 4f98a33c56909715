"""A brain that raises while handling an event does not stop the daemon: the failure is logged once with the event
and its traceback, counted, shown in the status, the brain goes back to its last good state, and the camera loop
carries on. The brain is the real p2p node with a fault injected on every 40th wand sighting (after the node has
changed its state in that event); the daemon runs in-process on a real Zenoh session on 127.0.0.1."""

from __future__ import annotations

import json
import logging

import numpy as np

from camnet.brain import Brain
from camnet.cli_daemon import free_ports
from camnet.daemon import Daemon, daemon_config_from_dict
from camnet.node import make_node, restore_node
from camnet.node.base import WandSighting
from camnet.transport.zenoh_transport import open_session, zenoh_config

FAIL_EVERY = 40
FRAMES = 400


class InjectedFaultError(RuntimeError):
    """Not a CamnetError: a bug, as a brain's bug in the field would be."""


class Faulty(Brain):
    """The real node, raising on every FAIL_EVERY-th wand sighting it is given, after handling it."""

    def __init__(self, inner, seen: dict) -> None:
        self.inner, self.seen = inner, seen
        self.name, self.channels, self.senses = inner.name, inner.channels, inner.senses
        self.node_id = inner.node_id

    @property
    def tick_s(self) -> float:
        return self.inner.tick_s

    def handle(self, event):
        out = self.inner.handle(event)
        if isinstance(event, WandSighting):
            self.seen["sightings"] += 1
            if self.seen["sightings"] % FAIL_EVERY == 0:
                self.inner.counters("changed_by_the_failing_event")
                self.seen["raised"] += 1
                raise InjectedFaultError(f"injected at sighting {self.seen['sightings']}")
        return out

    def wants(self, peer, channel):
        return self.inner.wants(peer, channel)

    def status(self):
        return self.inner.status()

    def snapshot(self):
        return self.inner.snapshot()


def test_a_brain_that_raises_is_contained_and_goes_back_to_its_last_good_state(tmp_path, caplog):
    seen = {"sightings": 0, "raised": 0, "restored": 0}

    def factory(cam, saved):
        if saved is None:
            inner = make_node(0, cam, cfg.calibration, np.random.default_rng(0))
        else:
            seen["restored"] += 1
            inner = restore_node(saved)
        return Faulty(inner, seen)

    ep = f"tcp/127.0.0.1:{free_ports(1)[0]}"
    session = open_session(zenoh_config(mode="router", listen=[ep]))
    url = "mock://wand?scenario=ring6&camera=0&seed=0&width=320&height=240&t0=0.0&realtime=0"
    cfg = daemon_config_from_dict({"node": {"id": 0, "camera": url, "network": "fault", "state_dir":
                                            str(tmp_path / "s"), "log_observations": False},
                                   "clock": {"save_interval_s": 0.2}, "calibration": {"wand_length_m": 0.6}})
    d = Daemon(cfg, session=session, brain_factory=factory)
    with caplog.at_level(logging.ERROR, logger="camnet.daemon"):
        d.run(max_frames=FRAMES, install_signals=False)
    n = seen["raised"]
    assert n >= 3 and seen["restored"] == n  # every failure: the brain rebuilt from its last good state
    assert d.frames == FRAMES and seen["sightings"] > n * FAIL_EVERY - 1  # the camera loop carried on
    assert d.brain_errors == {"calib": n} and d.errors >= n
    logged = [r for r in caplog.records if "failed handling" in r.getMessage()]
    assert len(logged) == 1, [r.getMessage() for r in logged]  # once per kind of failure, with its traceback
    assert "WandSighting" in logged[0].getMessage() and logged[0].exc_info[0] is InjectedFaultError
    st = json.loads(json.dumps(d.status(), default=str))
    assert st["brain_errors"] == {"calib": n}
    assert "InjectedFaultError" in st["last_error"] and "WandSighting" in st["last_error"]
    # what the failing events did to the brain was rolled back every time: the saved state has none of it
    saved = json.loads((tmp_path / "s" / "state.json").read_text())
    counters = saved["brains"]["calib"]["state"]["counters"]
    assert "changed_by_the_failing_event" not in counters and counters.get("received", 0) >= 0
    assert saved["brain_errors"] == {"calib": n}
