"""Faults injected into a real daemon at its hardware boundaries (docs/daemon.md, "Faults"). The daemon runs
in-process on a real Zenoh router on 127.0.0.1 (a free port, multicast scouting off) and is watched the way an
operator watches it, through its status replies over Zenoh:

* its camera (a mock camera of ring6 on the shared clock, `device=` / `stall_while=`: files standing in for the
  device node and for a hung sensor) is unplugged, plugged back, then stalls and recovers: the daemon reopens it
  on a bounded backoff, says so in status `camera_link`, and its brain keeps its state;
* its wall clock (an injected TimeSource) is set hours ahead and back while the monotonic clock runs on: the
  shared clock, the brain's event times and the timers carry on without a jump, and status `clock` reports the
  steps.
"""

from __future__ import annotations

import functools
import itertools
import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from camnet.cli_daemon import free_ports, wait_until
from camnet.daemon import Daemon, daemon_config_from_dict
from camnet.daemon_devices import Backoff, TimeSource
from camnet.node import make_node, restore_node
from camnet.status import query_status
from camnet.transport.zenoh_transport import open_session, zenoh_config

RING6 = "mock://wand?scenario=ring6&camera=0&seed=0&width=320&height=240"


_until = functools.partial(wait_until, poll_s=0.1)


class Running:
    """A daemon on its own thread with a router session of its own, and an operator client of it."""

    def __init__(self, tmp: Path, network: str, camera: str, *, clocks=None, brain_factory=None,
                 devices: dict | None = None, clock: dict | None = None) -> None:
        ep = f"tcp/127.0.0.1:{free_ports(1)[0]}"
        self.network = network
        cfg = daemon_config_from_dict({
            "node": {"id": 0, "camera": camera, "network": network, "state_dir": str(tmp / "state"),
                     "log_observations": False},
            "clock": {"epoch_unix_s": time.time() - 1.0, "save_interval_s": 0.5, "status_interval_s": 0.2,
                      **(clock or {})},
            "devices": devices or {},
            "calibration": {"wand_length_m": 0.6}})
        self.daemon = Daemon(cfg, session=open_session(zenoh_config(mode="router", listen=[ep])), clocks=clocks,
                             brain_factory=brain_factory)
        self.thread = threading.Thread(target=self.daemon.run, kwargs={"install_signals": False}, daemon=True)
        self.thread.start()
        self.operator = None
        self.operator = _until(lambda: self._connect(ep), 20.0, "the daemon's router to listen")
        self.last: dict | None = None

    def _connect(self, ep):
        try:
            return open_session(zenoh_config(mode="client", connect=[ep]))
        except Exception:
            return None

    def status(self) -> dict | None:
        self.last = query_status(self.operator, self.network, 1.0)["nodes"].get(0)
        return self.last

    def wait(self, pred, timeout_s: float, what: str) -> dict:
        return _until(lambda: (s := self.status()) is not None and pred(s) and s, timeout_s, what,
                      detail=lambda: json.dumps({k: (self.last or {}).get(k) for k in
                                                 ("camera_link", "clock", "frames", "measurements", "last_error")}))

    def stop(self) -> None:
        self.daemon.stop_event.set()
        self.thread.join(timeout=15.0)
        if self.operator is not None:
            self.operator.close()
        assert not self.thread.is_alive(), "the daemon did not stop"


def test_the_backoff_doubles_from_its_minimum_to_its_bound_and_resets():
    b = Backoff(0.5, 30.0)
    assert [b.next_s() for _ in range(9)] == [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 30.0, 30.0, 30.0]
    b.reset()
    assert b.next_s() == 0.5


@pytest.mark.slow
def test_an_unplugged_or_stalled_camera_is_reopened_with_backoff_and_the_brain_keeps_its_state(tmp_path):
    dev, stall = tmp_path / "video0", tmp_path / "stall"
    dev.touch()
    built = []

    def factory(cam, saved):  # the real node; counted so the test sees it is never rebuilt
        built.append(saved)
        if saved is not None:
            return restore_node(saved)
        return make_node(0, cam, run.daemon.cfg.calibration, np.random.default_rng(0))

    run = None
    run = Running(tmp_path, "faultcam", f"{RING6}&device={dev}&stall_while={stall}", brain_factory=factory,
                  devices={"camera_stall_s": 1.0, "reconnect_min_s": 0.2, "reconnect_max_s": 0.8})
    try:
        s0 = run.wait(lambda s: s["camera_link"]["state"] == "streaming" and s["measurements"] >= 5, 30.0,
                      "the camera to stream and the wand to be seen")
        assert s0["camera_link"]["reconnects"] == 0 and s0["camera_link"]["frame_age_s"] < 1.0

        dev.unlink()  # unplugged: reads fail, reopening fails until it is back
        s1 = run.wait(lambda s: s["camera_link"]["state"] == "reconnecting"
                      and s["camera_link"]["open_failures"] >= 3, 15.0, "failed reopens on the backoff")
        assert "unplugged" in s1["camera_link"]["last_error"] and "unplugged" in s1["last_error"]
        assert s1["camera_link"]["retry_in_s"] <= 0.8 + 1e-9  # bounded by devices.reconnect_max_s
        frames_out = s1["frames"]
        dev.touch()
        s2 = run.wait(lambda s: s["camera_link"]["state"] == "streaming" and s["frames"] > frames_out + 5
                      and s["measurements"] > s1["measurements"], 15.0, "the camera back")
        assert s2["camera_link"]["reconnects"] == 1

        stall.touch()  # open, but silent: reopened once no frame came for camera_stall_s
        s3 = run.wait(lambda s: s["camera_link"]["reconnects"] >= 2 and s["camera_link"]["state"] != "streaming",
                      15.0, "the silent camera to be reopened")
        assert "stalled" in s3["camera_link"]["last_error"] or "no frame" in s3["camera_link"]["last_error"]
        stall.unlink()
        s4 = run.wait(lambda s: s["camera_link"]["state"] == "streaming" and s["measurements"] > s3["measurements"]
                      and s["camera_link"]["frame_age_s"] < 1.0, 15.0, "the camera streaming again")

        # the brain was never rebuilt nor restored: what it had counted before the faults it still holds
        assert built == [None] and s4["brain_errors"] == {} and s4["starts"] == 1
        for k, v in s0["counters"].items():
            assert s4["counters"].get(k, 0) >= v, (k, s0["counters"], s4["counters"])
        assert s4["measurements"] > s2["measurements"] > s0["measurements"]
    finally:
        run.stop()
    saved = json.loads((tmp_path / "state" / "state.json").read_text())
    assert saved["detections"] == run.daemon.detections and saved["errors"] >= 3


class SteppedWall(TimeSource):
    """The system's monotonic clock, and a wall clock the test sets ahead or back (as `date -s` does)."""

    def __init__(self) -> None:
        self.step_s = 0.0

    def wall_s(self) -> float:
        return time.time() + self.step_s


def test_a_wall_clock_step_is_reported_and_not_followed(tmp_path):
    clocks = SteppedWall()
    times: list[float] = []  # every event time the brain is handed

    class Recording:
        def __init__(self, inner):
            self.inner = inner
            self.name, self.channels, self.senses = inner.name, inner.channels, inner.senses
            self.node_id = inner.node_id

        @property
        def tick_s(self):
            return self.inner.tick_s

        def handle(self, event):
            times.append(event.t_s)
            return self.inner.handle(event)

        def wants(self, peer, channel):
            return self.inner.wants(peer, channel)

        def status(self):
            return self.inner.status()

        def snapshot(self):
            return self.inner.snapshot()

    def factory(cam, saved):
        return Recording(restore_node(saved) if saved is not None else make_node(0, cam, run.daemon.cfg.calibration,
                                                                                  np.random.default_rng(0)))

    run = None
    run = Running(tmp_path, "faultclock", RING6, clocks=clocks, brain_factory=factory)
    state = tmp_path / "state" / "state.json"
    try:
        s0 = run.wait(lambda s: s["measurements"] >= 5, 30.0, "the wand to be seen")
        assert s0["clock"] == {"wall_step_s": pytest.approx(0.0, abs=0.05), "steps": 0}
        for n, step_s in enumerate((3 * 3600.0, -3 * 3600.0 - 7200.0), start=1):
            m_before, saved_before = s0["measurements"], state.stat().st_mtime_ns
            t_mono = time.monotonic()  # s0 was built at most a status interval (0.2 s) before this
            clocks.step_s += step_s
            s1 = run.wait(lambda s, n=n, m=m_before: s["clock"]["steps"] == n and s["measurements"] > m + 5, 15.0,
                          "the step to be reported while the wand is still seen")
            assert s1["clock"]["wall_step_s"] == pytest.approx(clocks.step_s, abs=0.5)
            assert "wall clock stepped" in s1["last_error"]
            # the shared clock ran on with the monotonic clock, not with the wall clock
            assert 0.0 < s1["t_s"] - s0["t_s"] < time.monotonic() - t_mono + 1.0
            _until(lambda sb=saved_before: state.stat().st_mtime_ns != sb, 10.0, "a state save after the step")
            s0 = s1
    finally:
        run.stop()
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert min(gaps) >= -1e-9, "the brain's event times went back"
    assert max(gaps) < 5.0, f"the brain's event times jumped by {max(gaps):.1f} s"


@pytest.mark.slow
def test_a_ptz_head_that_goes_silent_answers_garbage_or_disappears_is_reopened_and_the_daemon_survives(tmp_path):
    """The tracking daemon's head is the VISCA emulator on a pty behind a symlink (as udev's /dev/serial/by-id
    names a USB adapter): the line goes silent, then answers garbage, then the port vanishes and a new one appears
    under the name. Each time the head is closed, reopened on the backoff, and status `tracking` says so."""
    from camnet.drivers.ptz.emulator import ViscaEmulator
    from camnet.drivers.ptz.profiles import load_profile

    link = tmp_path / "ttyPTZ"
    emus = [ViscaEmulator(load_profile("evi-d70"), baud=0, time_scale=20.0).start()]
    link.symlink_to(emus[0].port)
    ep = f"tcp/127.0.0.1:{free_ports(1)[0]}"
    cfg = daemon_config_from_dict({
        "node": {"id": 0, "camera": "mock://targets?camera=0&targets=2&width=320&height=240", "network": "faultptz",
                 "state_dir": str(tmp_path / "state"), "brains": ["track"]},
        "clock": {"epoch_unix_s": time.time() - 1.0, "status_interval_s": 0.2},
        "devices": {"reconnect_min_s": 0.2, "reconnect_max_s": 0.8},
        "tracking": {"cameras": "ucr3", "head": str(link), "image_period_s": 0.5, "plan_s": 0.25}})
    d = Daemon(cfg, session=open_session(zenoh_config(mode="router", listen=[ep])))
    th = threading.Thread(target=d.run, kwargs={"install_signals": False}, daemon=True)
    th.start()
    operator = _until(lambda: _client(ep), 20.0, "the daemon's router to listen")
    last = {}

    def wait(pred, what, timeout_s=15.0):
        def get():
            s = query_status(operator, "faultptz", 1.0)["nodes"].get(0)
            last["s"] = s
            return s is not None and pred(s["tracking"]) and s
        return _until(get, timeout_s, what, detail=lambda: json.dumps((last.get("s") or {}).get("tracking"))[:1500])

    try:
        s = wait(lambda t: t["head_state"] == "ok" and t["commanded"] is not None and t["cycle"] >= 2,
                 "the head commanded", 30.0)
        assert s["tracking"]["head_errors"] == 0
        for n, fault in enumerate(("silent", "garbage", "gone"), start=1):
            if fault == "gone":  # the adapter unplugged: its pty closes, the name dangles, then a new one
                emus[-1].close()
                link.unlink()
            else:
                emus[-1].set_line_fault(fault)
            t = wait(lambda t: t["head_state"] == "reconnecting" and t["head_open_failures"] >= 1,
                     f"the {fault} head closed and its reopening failing")["tracking"]
            assert t["head_errors"] >= 1 and t["head_last_error"], t
            # what went wrong, said as the driver found it: no reply, or what arrived instead, or the port's error
            assert {"silent": "no reply", "garbage": "received", "gone": "VISCA port"}[fault] in t["head_last_error"], t
            if fault == "gone":
                emus.append(ViscaEmulator(load_profile("evi-d70"), baud=0, time_scale=20.0).start())
                link.symlink_to(emus[-1].port)
            else:
                emus[-1].set_line_fault(None)
            cycle = t["cycle"]
            t = wait(lambda t, n=n, c=cycle: t["head_state"] == "ok" and t["head_reconnects"] == n
                     and t["cycle"] > c + 2, f"the head back after {fault}")["tracking"]
        st = last["s"]
        assert st["brain_errors"] == {} and st["starts"] == 1 and th.is_alive()
        # the new head is commanded: it reaches the settings the brain sends it
        _until(lambda: (q := query_status(operator, "faultptz", 1.0)["nodes"].get(0)) is not None
               and q["tracking"]["commanded"] is not None
               and abs(emus[-1].state()["pan_deg"] - q["tracking"]["commanded"]["pan_deg"]) < 1.0, 10.0,
               "the new head at a commanded setting")
    finally:
        d.stop_event.set()
        th.join(timeout=15.0)
        operator.close()
        for e in emus:
            e.close()
    assert not th.is_alive()


def _client(ep):
    try:
        return open_session(zenoh_config(mode="client", connect=[ep]))
    except Exception:
        return None
