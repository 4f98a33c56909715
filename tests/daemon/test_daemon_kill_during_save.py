"""SIGKILL at random instants and inside state saves, into real `camnet daemon` processes on Zenoh over loopback
(two routers on free ports, multicast scouting off, mock cameras of ring6 on the shared clock): node 0, the owner
of the edge (0, 1), saves every 20 ms and is killed repeatedly (seeded: half the kills at a random instant, half as
soon as a save's temporary file appears, i.e. inside the save) while node 1 keeps running. After every kill
`state.json` parses and is the daemon's last save (never torn); the restart resumes from it (`starts` counts up,
the detections and the pair set it had gathered are kept) and removes the temporary file the kill left; the edge's
pair set grows across the kills. docs/daemon.md, "Faults"."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from camnet.cli_daemon import free_ports

KILLS = 4
SEED = 23
CAMERA = "mock://wand?scenario=ring6&camera={cam}&seed=0&width=320&height=240"


class Proc:
    """One daemon process (its own session, so its whole group can be killed) with its config and state dir."""

    def __init__(self, tmp: Path, node: int, network: str, epoch: float, listen: str, connect: str | None) -> None:
        self.state_dir = tmp / f"s{node}"
        self.state = self.state_dir / "state.json"
        self.log = tmp / f"node{node}.log"
        self.config = tmp / f"node{node}.toml"
        lines = ["[node]", f"id = {node}", f'camera = "{CAMERA.format(cam=node)}"', f'network = "{network}"',
                 f'state_dir = "{self.state_dir}"', "log_observations = false", f"neighbours = [{1 - node}]",
                 "[clock]", f"epoch_unix_s = {epoch!r}", "save_interval_s = 0.02",
                 "[zenoh]", f'listen = ["{listen}"]'] + ([f'connect = ["{connect}"]'] if connect else []) + [
                 "[calibration]", "wand_length_m = 0.6"]
        self.config.write_text("\n".join(lines) + "\n")
        self.p: subprocess.Popen | None = None

    def start(self) -> None:
        with open(self.log, "ab") as log:
            self.p = subprocess.Popen([sys.executable, "-m", "camnet", "-v", "daemon", "--config", str(self.config)],
                                      stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      start_new_session=True, env=dict(os.environ, OMP_NUM_THREADS="1"))

    def signal(self, sig: int) -> None:
        if self.p is not None and self.p.poll() is None:
            os.killpg(self.p.pid, sig)

    def leftovers(self) -> list[str]:
        return sorted(n for n in os.listdir(self.state_dir) if n.startswith(".state.json.")) \
            if self.state_dir.is_dir() else []

    def saved(self) -> dict | None:
        try:
            return json.loads(self.state.read_text())
        except (OSError, json.JSONDecodeError):
            return None


def _until(pred, timeout_s: float, what: str, proc: Proc | None = None, poll_s: float = 0.05):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = pred()
        if got:
            return got
        if proc is not None and proc.p is not None and proc.p.poll() is not None:
            raise AssertionError(f"daemon exited with {proc.p.returncode} waiting for {what}:\n"
                                 + proc.log.read_text()[-3000:])
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def _frames_with(saved: dict, peer: int) -> int:
    """Frames the node's pair set with `peer` holds (its snapshot's pair-set table)."""
    sets = saved["brains"]["calib"]["state"]["pairs"]["sets"]
    entry = sets.get(str(peer))
    return 0 if entry is None else len(entry["t_ms"])


@pytest.mark.slow
def test_sigkill_at_random_and_inside_saves_never_tears_the_state_and_the_restart_resumes(tmp_path):
    rng = np.random.default_rng(SEED)
    p0, p1 = free_ports(2)
    epoch = time.time() - 1.0
    net = f"kill{os.getpid()}"
    ep0, ep1 = f"tcp/127.0.0.1:{p0}", f"tcp/127.0.0.1:{p1}"
    one = Proc(tmp_path, 1, net, epoch, ep1, None)
    zero = Proc(tmp_path, 0, net, epoch, ep0, ep1)
    one.start()
    outcomes = []
    try:
        zero.start()
        prev = None
        for k in range(KILLS):
            start = k + 1

            def this_start_saved(start=start):
                s = zero.saved()
                return s is not None and s["starts"] == start and s["detections"] > 0 and s

            _until(this_start_saved, 20.0, f"start {start}'s first save with detections", zero)
            if k % 2 == 0:
                time.sleep(float(rng.uniform(0.2, 1.2)))
                how = "random instant"
            else:
                time.sleep(float(rng.uniform(0.2, 0.8)))
                _until(lambda: zero.leftovers(), 5.0, "a save in progress", zero, poll_s=0.0005)
                how = "inside a save"
            zero.signal(signal.SIGKILL)
            zero.p.wait(timeout=10.0)
            left = zero.leftovers()
            saved = zero.saved()
            assert saved is not None, f"kill {k + 1} ({how}) left a state.json that does not parse"
            assert saved["format"] == "camnet.daemon_state/3" and saved["starts"] == start
            if prev is not None:  # the restart had resumed from the save before: nothing it had was lost
                assert saved["detections"] >= prev["detections"]
                assert _frames_with(saved, 1) >= min(_frames_with(prev, 1), 600)
            outcomes.append({"kill": k + 1, "how": how, "temp_left": bool(left), "detections": saved["detections"],
                             "pair_frames": _frames_with(saved, 1)})
            prev = saved
            zero.start()
        _until(lambda: (s := zero.saved()) is not None and s["starts"] == KILLS + 1 and s, 20.0,
               "the last restart's first save", zero)
        assert not zero.leftovers(), "the restart removes what a killed save left"
        last = _until(lambda: (s := zero.saved()) is not None and _frames_with(s, 1) > outcomes[0]["pair_frames"]
                      and s, 20.0, "the pair set to grow past the first start's", zero)
        print(json.dumps(outcomes))
        assert any(o["temp_left"] for o in outcomes if o["how"] == "inside a save"), (
            f"no kill landed inside a save: {outcomes}")
        assert last["detections"] >= prev["detections"]
        zero.signal(signal.SIGTERM)
        assert zero.p.wait(timeout=15.0) == 0
    finally:
        for p in (zero, one):
            p.signal(signal.SIGKILL)
            if p.p is not None:
                p.p.wait(timeout=10.0)


def test_an_atomic_write_fsyncs_the_file_before_the_rename_and_the_directory_after(tmp_path, monkeypatch):
    """The order that makes a save durable across a power cut: content on disk, then the name, then the directory
    entry (os.fsync and os.replace observed through recording wrappers)."""
    from camnet.calib.formats import atomic_write_json

    calls = []
    fsync, replace = os.fsync, os.replace

    def rec_fsync(fd):
        calls.append(("fsync", "dir" if os.path.isdir(f"/proc/self/fd/{fd}") else "file"))
        return fsync(fd)

    def rec_replace(a, b):
        calls.append(("replace", Path(b).name))
        return replace(a, b)

    monkeypatch.setattr(os, "fsync", rec_fsync)
    monkeypatch.setattr(os, "replace", rec_replace)
    atomic_write_json(tmp_path / "state.json", {"a": 1})
    assert calls == [("fsync", "file"), ("replace", "state.json"), ("fsync", "dir")]
    assert json.loads((tmp_path / "state.json").read_text()) == {"a": 1}
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".state.json.")]


def test_a_log_row_cut_by_a_kill_is_dropped_at_the_restart_and_the_log_parses(tmp_path):
    """observations.csv is appended line by line; a kill inside a write leaves a partial last row. The restarted
    daemon (in-process here, a real Zenoh router on a free loopback port) cuts it off, so its own rows start on
    lines of their own and the shared-format reader takes the whole file."""
    from camnet.calib.formats import read_observations
    from camnet.daemon import Daemon, daemon_config_from_dict
    from camnet.transport.zenoh_transport import open_session, zenoh_config

    state = tmp_path / "s"
    state.mkdir()
    log = state / "observations.csv"
    log.write_text("camera_id,timestamp,u1,v1,u2,v2\n0,0.100000,10.000,20.000,30.000,40.000\n0,0.2000")
    url = "mock://wand?scenario=ring6&camera=0&seed=0&width=320&height=240&t0=5.0&realtime=0"
    cfg = daemon_config_from_dict({"node": {"id": 0, "camera": url, "network": "cut", "state_dir": str(state)},
                                   "calibration": {"wand_length_m": 0.6}})
    session = open_session(zenoh_config(mode="router", listen=[f"tcp/127.0.0.1:{free_ports(1)[0]}"]))
    Daemon(cfg, session=session).run(max_frames=30, install_signals=False)
    rows = log.read_text().splitlines()
    assert rows[1] == "0,0.100000,10.000,20.000,30.000,40.000" and not any(r.startswith("0,0.2000,") for r in rows)
    assert len(rows) > 2 and all(len(r.split(",")) == 6 for r in rows)
    assert len(read_observations(log).timestamp) == len(rows) - 1
