"""Where the simulated nodes live: in the simulator's process, or spread over worker processes.

The simulator (network.py) advances time in windows no longer than the radio's latency: an output sent inside a
window arrives after it, so the nodes' events in one window are independent of each other and any node may handle
its own in any process. A `NodeHost` holds some of the nodes and handles their events of a window in order; the
simulator puts what they send on the radio in one canonical order (event time, node, event, output), so the run
does not depend on how the nodes are spread (`workers`).

`LocalHosts` keeps one host in-process; `ProcessHosts` runs `workers` hosts, node i on host i mod workers: host 0
in the simulator's process and the others in child processes of the standard library's `multiprocessing` (fork).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import traceback
from dataclasses import dataclass

import numpy as np

from camnet.brain import Broadcast, EndOfData, MessageReceived, NeighbourDown, NeighbourUp, Tick
from camnet.errors import CamnetError
from camnet.geometry.camera import PinholeCamera
from camnet.node.base import WandSighting
from camnet.transport.base import send
from camnet.transport.memory import MemoryTransport

# kinds of events, in the order the same instant's events of one node are handled: (UP, t), (RX, t, src, payload,
# channel), (TICK, t), (SIGHT, t, t_capture, uv, wand), (END, t)
UP, RX, TICK, SIGHT, END = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class Build:
    """What a host needs to build its nodes and their transports."""

    approach: str
    node_config: dict
    baseline: dict
    seed: int
    cameras: dict[int, PinholeCamera]
    neighbours: dict[int, list[int]]  # the radio's one-hop neighbours of each node
    extra: dict  # the centralized base station's deployment knowledge (all intrinsics, the ids)


def _make(build: Build, i: int):
    from camnet.node.config import NodeConfig
    from camnet.sim.baselines import BaselineConfig
    from camnet.sim.nodes import make_sim_node

    cfg = NodeConfig.from_dict(build.node_config)
    return make_sim_node(build.approach, i, build.cameras[i], cfg, BaselineConfig(**build.baseline),
                         np.random.default_rng([build.seed, 100 + i]), **build.extra)


def _event(e):
    if e[0] == TICK:
        return Tick(e[1])
    if e[0] == SIGHT:
        return WandSighting(e[1], e[2], e[3], e[4])
    return EndOfData(e[1])


class NodeHost:
    """Some of the nodes, each driven through its own MemoryTransport, as the daemon drives its brain through
    Zenoh's."""

    def __init__(self, build: Build, ids: list[int]) -> None:
        self.nodes = {i: _make(build, i) for i in ids}
        self.transports = {i: MemoryTransport(i, build.neighbours[i]) for i in ids}
        for i, tr in self.transports.items():
            tr.set_interest(self.nodes[i].wants)

    def _drive(self, i: int, ev) -> None:
        tr = self.transports[i]
        tr.set_time(ev.t_s)
        send(tr, self.nodes[i].handle(ev))

    def run(self, batch: dict[int, list[tuple]]) -> dict[int, list]:
        """Each node's events of a window, in order. Per event: None for a broadcast its receiver did not want
        (not heard), else what the node sent, as plain tuples."""
        out = {}
        for i, events in batch.items():
            tr = self.transports[i]
            res = []
            for e in events:
                if e[0] == UP:
                    for up, k in tr.presence_changes():
                        self._drive(i, NeighbourUp(e[1], k) if up else NeighbourDown(e[1], k))
                elif e[0] == RX:
                    if not tr.deliver(e[2], e[3], e[1], e[4]):
                        res.append(None)
                        continue
                    for r in tr.receive():
                        self._drive(i, MessageReceived(r.t_rx_s, r.src, r.payload))
                else:
                    self._drive(i, _event(e))
                res.append([("b", o.payload, o.kind, o.channel) if isinstance(o, Broadcast)
                            else ("u", o.dst, o.payload, o.kind) for _, o in tr.take_outbox()])
            out[i] = res
        return out

    def sample(self) -> dict[int, tuple[dict, int]]:
        return {i: (n.estimates(), n.memory_bytes()) for i, n in self.nodes.items()}

    def outcome(self) -> dict[int, tuple[dict, dict]]:
        """Each node's estimates and counters: what the run's result needs of the nodes."""
        return {i: (n.estimates(), dict(n.counters)) for i, n in self.nodes.items()}

    def tick_s(self) -> float:
        """The shortest tick period the nodes want."""
        return min(n.tick_s for n in self.nodes.values())

    def cluster_figures(self) -> tuple[int, int]:
        """(clusters headed, protocol messages sent) over this host's nodes."""
        return (sum(n.status().clusters_headed for n in self.nodes.values()),
                sum(n.counters.get("protocol_msgs", 0) for n in self.nodes.values()))

    def snapshots(self) -> dict[int, dict]:
        return {i: n.snapshot() for i, n in self.nodes.items()}


class LocalHosts:
    """One host in the simulator's process (the nodes themselves are at hand: `nodes`)."""

    def __init__(self, build: Build, ids: list[int]) -> None:
        self.host = NodeHost(build, ids)
        self.nodes = self.host.nodes

    def run(self, batch: dict[int, list[tuple]]) -> dict[int, list]:
        return self.host.run(batch)

    def sample(self) -> dict[int, tuple[dict, int]]:
        return self.host.sample()

    def outcome(self) -> dict[int, tuple[dict, dict]]:
        return self.host.outcome()

    def tick_s(self) -> float:
        return self.host.tick_s()

    def cluster_figures(self) -> tuple[int, int]:
        return self.host.cluster_figures()

    def final_nodes(self) -> dict:
        return self.nodes

    def close(self) -> None:
        """(nothing to release)"""


def _serve(conn, build: Build, ids: list[int]) -> None:
    """A worker process: builds its nodes, then answers the simulator's requests until told to stop."""
    try:
        host = NodeHost(build, ids)
        conn.send(("ok", None))
        while True:
            cmd, arg = conn.recv()
            if cmd == "stop":
                return
            conn.send(("ok", getattr(host, cmd)(*arg)))
    except Exception as e:  # the simulator raises it, with the worker's traceback
        conn.send(("error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}"))


class ProcessHosts:
    """`workers` hosts: node i lives on host i mod workers; host 0 in the simulator's process (it would otherwise
    wait for the others), the rest in child processes."""

    def __init__(self, build: Build, ids: list[int], workers: int) -> None:
        ctx = mp.get_context("fork")
        self.parts = [[i for i in ids if i % workers == w] for w in range(workers)]
        self.parts = [p for p in self.parts if p]
        self.conns, self.procs = [], []
        for part in self.parts[1:]:
            a, b = ctx.Pipe()
            p = ctx.Process(target=_serve, args=(b, build, part), daemon=True)
            p.start()
            b.close()
            self.conns.append(a)
            self.procs.append(p)
        self.local = NodeHost(build, self.parts[0])
        for c in self.conns:
            self._answer(c)
        self.owner = {i: w for w, part in enumerate(self.parts) for i in part}  # 0: local, w: self.conns[w - 1]

    def _answer(self, conn):
        status, value = conn.recv()
        if status != "ok":
            raise CamnetError(f"a simulator worker failed: {value}")
        return value

    def _all(self, cmd: str) -> list:
        for c in self.conns:
            c.send((cmd, ()))
        return [getattr(self.local, cmd)()] + [self._answer(c) for c in self.conns]

    def run(self, batch: dict[int, list[tuple]]) -> dict[int, list]:
        per = [{} for _ in self.parts]
        for i, events in batch.items():
            per[self.owner[i]][i] = events
        busy = [w for w in range(1, len(self.parts)) if per[w]]
        for w in busy:
            self.conns[w - 1].send(("run", (per[w],)))
        out = self.local.run(per[0]) if per[0] else {}
        for w in busy:
            out.update(self._answer(self.conns[w - 1]))
        return out

    def sample(self) -> dict[int, tuple[dict, int]]:
        out: dict = {}
        for part in self._all("sample"):
            out.update(part)
        return out

    def outcome(self) -> dict[int, tuple[dict, dict]]:
        out: dict = {}
        for part in self._all("outcome"):
            out.update(part)
        return out

    def tick_s(self) -> float:
        return min(self._all("tick_s"))

    def cluster_figures(self) -> tuple[int, int]:
        figs = self._all("cluster_figures")
        return sum(f[0] for f in figs), sum(f[1] for f in figs)

    def final_nodes(self) -> dict:
        """The nodes, those of the child processes rebuilt here from their snapshots (what a restart would resume
        from): seconds for a large network, so the simulator asks for them only when its caller wants the nodes
        (`RunOptions.keep_nodes`)."""
        from camnet.sim.nodes import restore_sim_node

        snaps: dict = {}
        for c in self.conns:
            c.send(("snapshots", ()))
        for c in self.conns:
            snaps.update(self._answer(c))
        return dict(sorted({**self.local.nodes, **{i: restore_sim_node(s) for i, s in snaps.items()}}.items()))

    def close(self) -> None:
        for c in self.conns:
            with contextlib.suppress(BrokenPipeError, OSError):
                c.send(("stop", ()))
        for p in self.procs:
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
