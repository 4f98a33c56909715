"""Benchmark: faults injected into real daemons over Zenoh, each kind repeated — the calibration after it and the
state lost (docs/daemon.md, "Faults"; the table in docs/results.md, "Faults").

    OMP_NUM_THREADS=1 .venv/bin/python tests/bench/bench_faults.py [--runs 3] [--kinds camera-unplug,...]
        [--timeout-s 60] [--out faults.json]

Calibration faults, per run: two daemons of ring6 (cameras 0 and 1, configured neighbours, mock cameras on the
shared clock; routers on free loopback ports, multicast scouting off). Node 1 is a `camnet daemon` process that
stays up; node 0, the owner of the edge (0, 1), is a process for the kills and in-process for the others (the
wall clock is injected there). Once node 0 holds the edge's estimate and a pose the fault is injected at its
boundary and removed (a kill: the process restarted), and the run waits for node 0 to hold an edge estimate and a
pose again: "calibrated after" is that, with the seconds it took. "state lost" compares what node 0 held just
before the fault (its status; for a kill, the last state.json) with its first status after recovery: its
detections, each of its brain's counters and the frames of its pair set with node 1; anything that went down is
listed (none must be).

  camera-unplug   the camera's device file removed for 2 s (reads and reopens fail: DeviceError), then back
  camera-stall    the camera silent for 3 s (reads time out), with devices.camera_stall_s = 1 s
  sigkill-random  SIGKILL at a random instant (seeded) 0.1–1.5 s after a save
  sigkill-save    SIGKILL as soon as a save's temporary file appears (inside the save)
  wall-ahead      the wall clock set 3 h ahead (node 0's injected TimeSource), left there
  wall-back       the wall clock set 3 h back

PTZ faults, per run: one tracking daemon (mock://targets of ucr3, the real VISCA driver on the emulator's pty
behind a symlink): the line goes silent / answers garbage until the daemon has closed the port and 1 s more, or
the port vanishes for 2 s and a new one appears under the name. "calibrated after" is the head reconnected and
tracking on (its image cycle advancing); "state lost" the tracker's counters that went down or a rebuilt brain.

  ptz-silent, ptz-garbage, ptz-gone

Link faults, per run: nodes 0 and 1 in-process, each a router of its own, their only link a relay
(tests/daemon/test_daemon_link_faults.py, `Relay`: every put carried with its payload and dedupe tag, and the
liveliness tokens). "calibrated after" is the pair calibrated in camera 0's frame (for the delays: at all), with
camera 1's position error against ring6's truth; "state lost" as for the calibration faults, node 0 before the
fault against node 0 after it.

  link-delay      every sample delayed uniform(0, 0.6 s) (out of order) and 30 % of them delivered twice, from the
                  start (the seconds are to the first calibration)
  link-delay-3s   every sample delayed uniform(0, 3 s): past the 1 s match window for two thirds of the sightings
  partition-short the link cut (samples and tokens) once the pair is calibrated, for 2 s after node 1 has left
                  node 0's view (within clock.neighbour_grace_s, 10 s), then healed
  partition-long  the same with neighbour_grace_s = 1 s: the cut outlasts the grace by 1.5 s
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

CAL_KINDS = ("camera-unplug", "camera-stall", "sigkill-random", "sigkill-save", "wall-ahead", "wall-back")
PTZ_KINDS = ("ptz-silent", "ptz-garbage", "ptz-gone")
LINK_KINDS = ("link-delay", "link-delay-3s", "partition-short", "partition-long")
ALL_KINDS = CAL_KINDS + PTZ_KINDS + LINK_KINDS
CAMERA = "mock://wand?scenario=ring6&camera={cam}&seed=0&width=320&height=240"


def _until(pred, timeout_s: float, poll_s: float = 0.1):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = pred()
        if got:
            return got
        time.sleep(poll_s)
    return None


def _lines(node: int, net: str, epoch: float, listen: str, connect: str | None, state_dir: Path, camera: str,
           save_s: float) -> list[str]:
    return (["[node]", f"id = {node}", f'camera = "{camera}"', f'network = "{net}"', f'state_dir = "{state_dir}"',
             "log_observations = false", f"neighbours = [{1 - node}]",
             "[clock]", f"epoch_unix_s = {epoch!r}", f"save_interval_s = {save_s}", "status_interval_s = 0.2",
             "[devices]", "camera_stall_s = 1.0", "reconnect_min_s = 0.2", "reconnect_max_s = 1.0",
             "[zenoh]", f'listen = ["{listen}"]'] + ([f'connect = ["{connect}"]'] if connect else [])
            + ["[calibration]", "wand_length_m = 0.6"])


def _spawn(config: Path, log: Path) -> subprocess.Popen:
    with open(log, "ab") as f:
        return subprocess.Popen([sys.executable, "-m", "camnet", "-v", "daemon", "--config", str(config)],
                                stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                                env=dict(os.environ, OMP_NUM_THREADS="1"))


def _kill(p: subprocess.Popen | None, sig=signal.SIGKILL) -> None:
    if p is not None and p.poll() is None:
        os.killpg(p.pid, sig)
        p.wait(timeout=15.0)


def _held(status_or_state: dict, from_state: bool) -> dict:
    """What node 0 holds: detections, brain counters, frames of its pair set with node 1."""
    if from_state:
        st = status_or_state["brains"]["calib"]["state"]
        sets = st["pairs"]["sets"]
        return {"detections": status_or_state["detections"], "counters": dict(st["counters"]),
                "pair_frames": len(sets["1"]["t_ms"]) if "1" in sets else 0}
    p = status_or_state["pairs"].get("1") or {}
    return {"detections": status_or_state["measurements"], "counters": dict(status_or_state["counters"]),
            "pair_frames": p.get("correspondences") or 0}


def _lost(before: dict, after: dict) -> list[str]:
    out = [k for k in ("detections", "pair_frames") if after[k] < before[k]]
    out += [f"counters.{k}" for k, v in before["counters"].items() if after["counters"].get(k, 0) < v]
    return out


def _calibrated(s: dict | None) -> bool:
    return bool(s and s["calibrated"] and (s["pairs"].get("1") or {}).get("calibrated"))


class SteppedWall:
    """The system's monotonic clock and a wall clock set ahead or back by `step_s`."""

    def __init__(self) -> None:
        self.step_s = 0.0

    def wall_s(self) -> float:
        return time.time() + self.step_s

    def monotonic_s(self) -> float:
        return time.monotonic()


def cal_run(kind: str, seed: int, tmp: Path, timeout_s: float) -> dict:
    from camnet.cli_daemon import free_ports
    from camnet.daemon import Daemon, daemon_config_from_dict
    from camnet.status import query_status
    from camnet.transport.zenoh_transport import open_session, zenoh_config

    rng = np.random.default_rng([seed, CAL_KINDS.index(kind)])
    p0, p1 = free_ports(2)
    ep0, ep1 = f"tcp/127.0.0.1:{p0}", f"tcp/127.0.0.1:{p1}"
    net, epoch = f"bf{os.getpid()}{seed}{CAL_KINDS.index(kind)}", time.time() - 1.0
    dev, stall = tmp / "video0", tmp / "stall"
    dev.touch()
    s0dir = tmp / "s0"
    cfg1 = tmp / "node1.toml"
    cfg1.write_text("\n".join(_lines(1, net, epoch, ep1, None, tmp / "s1", CAMERA.format(cam=1), 2.0)) + "\n")
    one = _spawn(cfg1, tmp / "node1.log")
    in_process = not kind.startswith("sigkill")
    cam0 = CAMERA.format(cam=0) + (f"&device={dev}&stall_while={stall}" if in_process else "")
    lines0 = _lines(0, net, epoch, ep0, ep1, s0dir, cam0, 2.0 if in_process else 0.02)
    clocks = SteppedWall()
    zero = d0 = th = None
    operator = None
    out = {"kind": kind, "seed": seed}
    try:
        if in_process:
            import tomllib

            d0 = Daemon(daemon_config_from_dict(tomllib.loads("\n".join(lines0))), clocks=clocks)
            th = threading.Thread(target=d0.run, kwargs={"install_signals": False}, daemon=True)
            th.start()
        else:
            cfg0 = tmp / "node0.toml"
            cfg0.write_text("\n".join(lines0) + "\n")
            zero = _spawn(cfg0, tmp / "node0.log")

        def connect():
            try:
                return open_session(zenoh_config(mode="client", connect=[ep1]))
            except Exception:
                return None

        operator = _until(connect, 30.0, 0.3)

        def status():
            return query_status(operator, net, 1.0)["nodes"].get(0)

        t0 = time.monotonic()
        s = _until(lambda: (x := status()) is not None and _calibrated(x) and x, timeout_s)
        if s is None:
            return {**out, "error": "node 0 did not calibrate before the fault"}
        out["t_first_calibrated_s"] = time.monotonic() - t0
        state = s0dir / "state.json"
        if kind.startswith("sigkill"):
            if kind == "sigkill-random":
                time.sleep(float(rng.uniform(0.1, 1.5)))
            else:
                _until(lambda: any(n.startswith(".state.json.") for n in os.listdir(s0dir)), 10.0, 0.0)
            _kill(zero)
            out["temp_left"] = any(n.startswith(".state.json.") for n in os.listdir(s0dir))
            try:
                saved = json.loads(state.read_text())
                out["state_parses"] = True
            except (OSError, json.JSONDecodeError):
                return {**out, "state_parses": False, "error": "torn state file"}
            before = _held(saved, True)
            t_fault = time.monotonic()
            zero = _spawn(tmp / "node0.toml", tmp / "node0.log")
            # its first status with node 1 present (a status lists the pairs of the neighbours present)
            first = _until(lambda: (x := status()) is not None and x["starts"] == 2 and "1" in x["pairs"] and x,
                           timeout_s)
            if first is None:
                return {**out, "error": "the restarted node 0 did not answer"}
            out["resumed_calibrated"] = bool(first["calibrated"])
        else:
            before = _held(s, False)
            t_fault = time.monotonic()
            if kind == "camera-unplug":
                dev.unlink()
                _until(lambda: (x := status()) and x["camera_link"]["state"] == "reconnecting", 10.0)
                time.sleep(2.0)
                dev.touch()
            elif kind == "camera-stall":
                stall.touch()
                time.sleep(3.0)
                stall.unlink()
            else:
                clocks.step_s = (3.0 if kind == "wall-ahead" else -3.0) * 3600.0
                _until(lambda: (x := status()) and x["clock"]["steps"] >= 1, 10.0)
            first = _until(lambda: (x := status()) is not None and x["camera_link"]["state"] == "streaming"
                           and x["camera_link"]["frame_age_s"] is not None and x["camera_link"]["frame_age_s"] < 1.0
                           and x, timeout_s)
            if first is None:
                return {**out, "error": "node 0's camera did not stream again"}
            out["reconnects"] = first["camera_link"]["reconnects"]
            out["clock_steps"] = first["clock"]["steps"]
        after = _until(lambda: (x := status()) is not None and _calibrated(x) and x, timeout_s)
        out["calibrated_after"] = after is not None
        out["t_calibrated_after_s"] = None if after is None else time.monotonic() - t_fault
        out["lost"] = _lost(before, _held(first, False))
        out["before"], out["after"] = before["pair_frames"], _held(first, False)["pair_frames"]
        return out
    finally:
        if operator is not None:
            operator.close()
        if d0 is not None:
            d0.stop_event.set()
            th.join(timeout=15.0)
        _kill(zero)
        _kill(one)


def ptz_run(kind: str, seed: int, tmp: Path, timeout_s: float) -> dict:
    from camnet.drivers.ptz.emulator import ViscaEmulator
    from camnet.drivers.ptz.profiles import load_profile

    from camnet.cli_daemon import free_ports
    from camnet.daemon import Daemon, daemon_config_from_dict
    from camnet.status import query_status
    from camnet.transport.zenoh_transport import open_session, zenoh_config

    link = tmp / "ttyPTZ"
    emus = [ViscaEmulator(load_profile("evi-d70"), baud=0, time_scale=20.0).start()]
    link.symlink_to(emus[0].port)
    ep = f"tcp/127.0.0.1:{free_ports(1)[0]}"
    net = f"bp{os.getpid()}{seed}{PTZ_KINDS.index(kind)}"
    cfg = daemon_config_from_dict({
        "node": {"id": 0, "camera": f"mock://targets?camera=0&targets=2&seed={seed}&width=320&height=240",
                 "network": net, "state_dir": str(tmp / "state"), "brains": ["track"]},
        "clock": {"epoch_unix_s": time.time() - 1.0, "status_interval_s": 0.2},
        "devices": {"reconnect_min_s": 0.2, "reconnect_max_s": 1.0},
        "tracking": {"cameras": "ucr3", "head": str(link), "image_period_s": 0.5, "plan_s": 0.25}})
    d = Daemon(cfg, session=open_session(zenoh_config(mode="router", listen=[ep])))
    th = threading.Thread(target=d.run, kwargs={"install_signals": False}, daemon=True)
    th.start()
    operator = None
    out = {"kind": kind, "seed": seed}
    try:
        def connect():
            try:
                return open_session(zenoh_config(mode="client", connect=[ep]))
            except Exception:
                return None

        operator = _until(connect, 30.0, 0.3)

        def tracking():
            s = query_status(operator, net, 1.0)["nodes"].get(0)
            return None if s is None else s["tracking"]

        t = _until(lambda: (x := tracking()) and x["head_state"] == "ok" and x["commanded"] and x["cycle"] >= 2
                   and x, timeout_s)
        if t is None:
            return {**out, "error": "the tracking daemon did not command its head"}
        before = dict(t["counters"])
        t_fault = time.monotonic()
        if kind == "ptz-gone":
            emus[-1].close()
            link.unlink()
            time.sleep(2.0)
            emus.append(ViscaEmulator(load_profile("evi-d70"), baud=0, time_scale=20.0).start())
            link.symlink_to(emus[-1].port)
        else:  # the line fault lasts until the daemon has closed the port, and 1 s more
            emus[-1].set_line_fault(kind.removeprefix("ptz-"))
            _until(lambda: (x := tracking()) and x["head_state"] == "reconnecting", timeout_s)
            time.sleep(1.0)
            emus[-1].set_line_fault(None)
        down = _until(lambda: (x := tracking()) and x["head_reconnects"] >= 1 and x["head_state"] == "ok" and x,
                      timeout_s)
        if down is None:
            return {**out, "error": "the head was not reconnected"}
        c = down["cycle"]
        after = _until(lambda: (x := tracking()) and x["cycle"] > c + 2 and x, timeout_s)
        out["calibrated_after"] = after is not None  # tracking on, head back
        out["t_calibrated_after_s"] = time.monotonic() - t_fault
        out["reconnects"] = down["head_reconnects"]
        out["head_errors"] = down["head_errors"]
        out["lost"] = [f"counters.{k}" for k, v in before.items() if (after or down)["counters"].get(k, 0) < v]
        out["brain_errors"] = query_status(operator, net, 1.0)["nodes"][0]["brain_errors"]
        return out
    finally:
        if operator is not None:
            operator.close()
        d.stop_event.set()
        th.join(timeout=15.0)
        for e in emus:
            e.close()


def link_run(kind: str, seed: int, tmp: Path, timeout_s: float) -> dict:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "daemon"))
    from test_daemon_link_faults import Pair, _calibrated_pair, _pose, _truth_0_1

    relay_kw = {"link-delay": {"delay_s": 0.6, "duplicate": 0.3}, "link-delay-3s": {"delay_s": 3.0}}.get(kind, {})
    p = Pair(tmp, f"bl{os.getpid()}{seed}{LINK_KINDS.index(kind)}", grace_s=1.0 if kind == "partition-long" else 10.0,
             seed=seed, **relay_kw)
    out = {"kind": kind, "seed": seed}
    try:
        t0 = time.monotonic()
        got = _until(lambda: _calibrated_pair(p), timeout_s)
        if got is None:
            return {**out, "calibrated_after": False, "lost": [], "error": "the pair did not calibrate"}
        s0, s1 = got
        t_fault = t0
        before = _held(s0, False)
        if kind.startswith("partition"):
            t_fault = time.monotonic()
            p.relay.cut()
            _until(lambda: (s := p.status(1)) and 0 not in s["present"], timeout_s)
            time.sleep(2.0 if kind == "partition-short" else 2.5)
            out["calibrated_during"] = bool(p.status(1)["calibrated"])
            p.relay.heal()
            got = _until(lambda: (x := _calibrated_pair(p)) and (x[0]["pairs"].get("1") or {}).get(
                "correspondences", 0) >= before["pair_frames"] and x, timeout_s)
            if got is None:
                return {**out, "calibrated_after": False, "lost": [], "error": "the pair did not calibrate again"}
            out["moved_mm"] = 1e3 * float(np.linalg.norm(_pose(got[1])[:3, 3] - _pose(s1)[:3, 3]))
            s0, s1 = got
        out["calibrated_after"] = True
        out["t_calibrated_after_s"] = time.monotonic() - t_fault
        T = np.linalg.inv(_pose(s0)) @ _pose(s1)
        out["error_mm"] = 1e3 * float(np.linalg.norm(T[:3, 3] - _truth_0_1()[:3, 3]))
        out["lost"] = _lost(before, _held(s0, False))
        out["duplicates_dropped"] = sum(p.status(i)["traffic"]["duplicates_dropped"] for i in (0, 1))
        out["out_of_order"] = p.relay.late
        return out
    finally:
        p.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3, help="runs per fault kind (seeds 0..runs-1)")
    ap.add_argument("--kinds", default=",".join(ALL_KINDS))
    ap.add_argument("--timeout-s", type=float, default=60.0, help="the longest wait for each step of a run")
    ap.add_argument("--out", type=Path, default=None, help="write every run's record as JSON")
    args = ap.parse_args()
    import logging

    logging.basicConfig(level=logging.ERROR)
    kinds = [k for k in args.kinds.split(",") if k]
    bad = [k for k in kinds if k not in ALL_KINDS]
    if bad:
        ap.error(f"unknown kinds {bad}; expected some of {', '.join(ALL_KINDS)}")
    records = []
    for kind in kinds:
        for seed in range(args.runs):
            with tempfile.TemporaryDirectory(prefix=f"bench_faults_{kind}_") as d:
                run = cal_run if kind in CAL_KINDS else ptz_run if kind in PTZ_KINDS else link_run
                r = run(kind, seed, Path(d), args.timeout_s)
            print(json.dumps(r), flush=True)
            records.append(r)
    print("\n| fault | runs | calibrated after (runs) | seconds to it after the fault (median, max) | state lost |"
          "\n| --- | --- | --- | --- | --- |")
    for kind in kinds:
        rs = [r for r in records if r["kind"] == kind]
        ok = [r for r in rs if r.get("calibrated_after")]
        ts = [r["t_calibrated_after_s"] for r in ok]
        lost = sorted({x for r in rs for x in r.get("lost", [])} | {r["error"] for r in rs if "error" in r})
        extra = ""
        if kind.startswith("sigkill"):
            extra = (f"; state.json parsed after {sum(r.get('state_parses', False) for r in rs)}/{len(rs)} kills, "
                     f"{sum(r.get('temp_left', False) for r in rs)} inside a save, resumed calibrated "
                     f"{sum(r.get('resumed_calibrated', False) for r in rs)}/{len(rs)}")
        if kind in LINK_KINDS and ok:
            extra = f"; camera 1 {max(r['error_mm'] for r in ok):.1f} mm from the truth at most"
            if kind.startswith("partition"):
                extra += (f", moved {max(r['moved_mm'] for r in ok):.1f} mm across it at most, calibrated during it "
                          f"{sum(r['calibrated_during'] for r in ok)}/{len(ok)}")
            else:
                extra += (f", {sum(r['out_of_order'] for r in ok)} samples out of order, "
                          f"{sum(r['duplicates_dropped'] for r in ok)} duplicates dropped")
        print(f"| {kind} | {len(rs)} | {len(ok)} | "
              + (f"{np.median(ts):.1f}, {max(ts):.1f}" if ts else "-") + f" | {', '.join(lost) or 'none'}{extra} |")
    if args.out:
        args.out.write_text(json.dumps(records, indent=1))


if __name__ == "__main__":
    main()
