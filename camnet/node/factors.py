"""The factor solve: the network's bundle adjustment, split into one factor per node, solved by its nodes.

**Factors.** A node owns the multi-view frames in which it holds more sightings than any observing neighbour
(p2p: agreed by a census of view counts, `Census`; cluster: a head owns the frames it collected), so each sighting
counts once. Its owned frames, with the wand fitted to the current poses and eliminated, are one Gaussian factor
over its own and its neighbours' poses (`factor_math.linearize_factor`). To first order the factors sum to the central
solve's reduced camera system, restricted to what one-hop radio can gather.

**Epochs** of `factors.epoch_s` on the shared clock. At an epoch's start each node relinearises its factor at its
own pose and the poses its neighbours broadcast; in the epoch, `factors.cheb_iterations` iterations of the
**Chebyshev semi-iteration** solve the Gauss-Newton system H δ = g (H, g the sums of the factors' Λ, η)
preconditioned by each pose's own block of H: at an iteration's start each factor sends each pose its gradient at
the poses' latest trial points (`SolveStepMsg`; with the diagonal block at iteration 0, `FactorMsg`), at its middle
each pose takes its Chebyshev step and sends its trial point. The factors' optimum is the iteration's fixed point,
so an epoch is one inexact Gauss-Newton step of the network's bundle adjustment and the epochs converge to it.
Every pose iterates, the reference's too (a **free gauge**: the system is singular only along the network's rigid
motions, which the iteration does not excite, and the mode "the network turning about a fixed reference" is gone);
at the epoch's end the reference sends the rigid motion W that takes it back (`GaugeMsg`), relayed once by every
node over its links of the solve, and every pose moves to T_new W. A step is not taken when the pose missed more
than `factors.max_missing` of its gradients; a step longer than `factors.step_max_m` or `factors.step_max_deg` is
shortened to that length (a trust region: the step of a pose far from the optimum, from a linearisation far from
it, is least reliable, and a refused step would leave the pose where it is for good). The pose is published after
each epoch.

Every message crosses one hop. The part reads the node's pose, neighbours and frames, and writes the pose only
through `pose.GlobalPose.take_factor_pose`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from camnet import wire
from camnet.brain import Output, Unicast
from camnet.geometry import se3
from camnet.node import factor_math
from camnet.node.base import Counters, broadcast
from camnet.node.cameras import PeerCameras
from camnet.node.config import NodeConfig
from camnet.node.frames import MultiView
from camnet.node.pose import GlobalPose
from camnet.state import F32Array

# the solve's state as an embedded node stores it, in the wire's float32: a diagonal block (21 numbers) with its
# gradient (6) and the pose it is linearised at (6), a pose 6 numbers, the factor its upper triangle and η
MSG_BYTES = (27 + 6) * 4
POSE_BYTES = 6 * 4
CENSUS_LIVE_MS = 120_000  # view counts of frames older than this behind the horizon are stored or gone
LIN_HISTORY = 32  # own broadcast poses remembered, for messages linearised at them


def tie_rank(t_ms: int, node_id: int) -> int:
    """Who wins a tie for frame t_ms among nodes holding as many of its sightings: a hash of (t_ms, id) both ends
    compute, so tied frames spread over the tied nodes (the lower id would own them all, and could keep only its
    `frames.capacity` of them: in a network where everyone hears everyone, most frames)."""
    x = ((t_ms & 0xFFFFFFFF) * 0x9E3779B1 ^ (node_id + 1) * 0x85EBCA77) & 0xFFFFFFFF
    x ^= x >> 15
    x = (x * 0x2C1B3C6D) & 0xFFFFFFFF
    return x ^ (x >> 12)


def _round(t_s: float, period_s: float, phase: float = 0.0) -> float:
    """The index of the round (of `period_s`, starting at `phase` of a period) that t_s falls in."""
    return math.floor(t_s / period_s - phase) if math.isfinite(t_s) else -math.inf


# ------------------------------------------------------------------------------------------------
# Who owns a frame (p2p)
# ------------------------------------------------------------------------------------------------
@dataclass
class CensusState:
    best: dict[int, tuple[int, int]] = field(default_factory=dict)  # t_ms -> (count, tie rank) of the best other
    outbox: list[tuple[int, int]] = field(default_factory=list)  # own frames' (t_ms, count) to announce
    t_sent_s: float = -math.inf


class Census:
    """p2p's ownership of multi-view frames: each node announces how many cameras saw each of its frames
    (`FrameCensusMsg`, 3 bytes a frame, every `factors.census_interval_s`); a frame is owned by the node that
    holds most of its sightings (ties: `tie_rank`)."""

    def __init__(self, node_id: int, interval_s: float, state: CensusState | None = None) -> None:
        self.node_id = node_id
        self.interval_s = interval_s
        self.state = state or CensusState()

    def note(self, joined: list[tuple[int, int]]) -> None:
        self.state.outbox += joined

    def on_message(self, msg: wire.FrameCensusMsg, horizon_ms: int) -> None:
        live = horizon_ms - CENSUS_LIVE_MS
        best = self.state.best
        for t, n in msg.entries:
            if t < live:
                continue
            key = (n, tie_rank(t, msg.sender))
            cur = best.get(t)
            if cur is None or key > cur:
                best[t] = key

    def tick(self, t_s: float, horizon_ms: int, kept_t_ms: list[int]) -> list[Output]:
        st = self.state
        if not st.outbox or t_s - st.t_sent_s < self.interval_s:
            return []
        st.t_sent_s = t_s
        entries = sorted(st.outbox)
        st.outbox = []
        out = []
        while entries:
            t0 = entries[0][0]
            chunk = [e for e in entries[:1000] if e[0] - t0 <= 0xFFFF]
            entries = entries[len(chunk):]
            out.append(broadcast(wire.FrameCensusMsg(self.node_id, t0, tuple(chunk)), "census"))
        live = horizon_ms - CENSUS_LIVE_MS
        kept = set(kept_t_ms)
        st.best = {t: v for t, v in st.best.items() if t >= live or t in kept}
        return out

    def owns(self, t_ms: int, n_views: int) -> bool:
        return self.owns_each([(t_ms, n_views)])[0]

    def owns_each(self, frames: list[tuple[int, int]]) -> list[bool]:
        """`owns` of each (t_ms, n_views), in one call (a full frame set asks for a cell's frames at a time)."""
        best, me = self.state.best, self.node_id
        return [(b := best.get(t)) is None or b <= (n, tie_rank(t, me)) for t, n in frames]

    def memory_bytes(self) -> int:
        return (len(self.state.best) + len(self.state.outbox)) * 16


# ------------------------------------------------------------------------------------------------
# The solve
# ------------------------------------------------------------------------------------------------
@dataclass
class Factor:
    """This node's factor as linearised at an epoch's start: Λ, η over the poses of `scope` (T_cam_world, left
    perturbations), and for each the pose it is linearised at with the broadcast seq that pose was sent with."""

    scope: list[int]
    info: F32Array
    eta: F32Array
    lin: dict[int, tuple[np.ndarray, int]]


@dataclass
class Gradient:
    iteration: int
    g: np.ndarray
    T_lin: np.ndarray
    seq: int


@dataclass
class PendingStep:
    """A pose's Chebyshev step waiting for the reference's gauge."""

    epoch: int
    T_new: np.ndarray
    T_base: np.ndarray
    D: np.ndarray


@dataclass
class FactorsState:
    active: bool = True  # taking part (a node short of radio budget leaves the solve)
    factor: Factor | None = None
    t_factor_s: float = -math.inf  # the last factor step
    t_pose_s: float = -math.inf  # the last pose step
    lin_hist: dict[int, np.ndarray] = field(default_factory=dict)  # own broadcast seq -> T_cam_world then
    # as a factor, the scope's latest trial displacements (pose -> (iteration, ξ)); as a pose, the factors'
    # diagonal blocks and latest gradients, the epoch's base pose, iterate, last increment and ρ
    trial: dict[int, tuple[int, np.ndarray]] = field(default_factory=dict)
    diag: dict[int, np.ndarray] = field(default_factory=dict)
    grads: dict[int, Gradient] = field(default_factory=dict)
    base: np.ndarray | None = None
    x: np.ndarray = field(default_factory=lambda: np.zeros(6))
    d: np.ndarray = field(default_factory=lambda: np.zeros(6))
    rho: float = 0.0
    heard: list[int] = field(default_factory=lambda: [0, 0])  # gradients heard for their iteration, expected
    # the free gauge: the last epoch's links of the solve, the step waiting for the gauge, the gauges heard
    links: set[int] = field(default_factory=set)
    pending: PendingStep | None = None
    gauges: dict[int, np.ndarray] = field(default_factory=dict)


class FactorSolve:
    """`on_moved()` is called when the factor solve moved the pose (the node broadcasts it: the next epoch's
    factors are linearised at it). `linearize()` makes the node's factor at an epoch's start (its own frames by
    default; a test may give a factor of its own)."""

    def __init__(self, node_id: int, cam, config: NodeConfig, counters: Counters, pose: GlobalPose,
                 cameras: PeerCameras, frames: MultiView, census: Census | None, on_moved: Callable[[], None],
                 state: FactorsState | None = None) -> None:
        self.node_id = node_id
        self.cam = cam
        self.config = config
        self.fc = config.factors
        self.count = counters
        self.pose = pose
        self.cameras = cameras
        self.frames = frames
        self.census = census
        self.on_moved = on_moved
        self.state = state or FactorsState()
        self.linearize: Callable[[], Factor | None] = self._linearize

    # -- the schedule -----------------------------------------------------------------------------------
    def epoch(self, t_s: float) -> tuple[int, float]:
        """The epoch t_s is in on the shared clock, and when it started."""
        e = math.floor(t_s / self.fc.epoch_s + 1e-9)
        return e, e * self.fc.epoch_s

    def tick(self, t_s: float) -> list[Output]:
        if not self.state.active:
            return []
        st = self.state
        out: list[Output] = []
        dt, m = self.fc.cheb_interval_s, self.fc.cheb_iterations
        r_f, r_v = _round(t_s, dt), _round(t_s, dt, 0.5)
        due_f = r_f > _round(st.t_factor_s, dt)
        due_v = r_v > _round(st.t_pose_s, dt, 0.5)
        # in their order on the clock, when one tick is late for both (a pose's step at an epoch's end comes
        # before the factors' relinearisation that starts the next)
        if due_v and (not due_f or r_v + 0.5 < r_f):
            st.t_pose_s = t_s
            out += self._pose_step(int(r_v % m), t_s)
            due_v = False
        if due_f:
            st.t_factor_s = t_s
            out += self._factor_step(int(r_f % m))
        if due_v:
            st.t_pose_s = t_s
            out += self._pose_step(int(r_v % m), t_s)
        return out

    # -- participation --------------------------------------------------------------------------------
    def set_active(self, active: bool) -> None:
        """Join or leave the solve (the radio budget); leaving forgets the solve's state."""
        if active == self.state.active:
            return
        self.reset()
        self.state.active = active
        if not active:
            self.pose.leave_factors()
            self.count("factors_left_for_budget")

    def reset(self) -> None:
        """The reference changed: the solve's messages and poses are in the old reference's frame."""
        st = self.state
        for d in (st.lin_hist, st.trial, st.gauges):
            d.clear()
        self._epoch_end()
        st.pending = None
        st.factor = None

    def forget_pose(self, k: int) -> None:
        """Neighbour k's pose moved to another reference: its trial points are in the old one."""
        self.state.trial.pop(k, None)

    def drop_neighbour(self, k: int) -> None:
        st = self.state
        for d in (st.trial, st.diag, st.grads):
            d.pop(k, None)

    def note_published(self, seq: int, T_world_cam: np.ndarray) -> None:
        """The node broadcast its pose with `seq`: neighbours' factors cite it as the point their messages are
        linearised at."""
        hist = self.state.lin_hist
        hist[seq] = se3.inverse(T_world_cam)
        for q in [q for q in hist if ((seq - q) & 0xFFFF) >= LIN_HISTORY]:
            del hist[q]

    # -- the factor -----------------------------------------------------------------------------------
    def owned_frames(self, posed: set[int]) -> list[dict[int, np.ndarray]]:
        """The frames this node owns, restricted to the posed neighbours (each sighting enters one factor)."""
        out = []
        local = self.frames.local
        for t, u, d in zip(local.t_ms, local.own, local.nbr, strict=True):
            if self.census is not None and not self.census.owns(t, 1 + len(d)):
                continue
            views = {k: v for k, v in d.items() if k in posed}
            if views:
                views[self.node_id] = u
                out.append(views)
        return out

    def _linearize(self) -> Factor | None:
        """This node's factor at its own pose and its neighbours' broadcast ones, or None (no pose, or too few
        owned frames)."""
        if not self.pose.has_pose():
            return None
        nbrs = self.pose.state.neighbours
        posed = set(self.pose.posed())
        frames = self.owned_frames(posed)
        if len(frames) < self.fc.min_frames:
            return None
        lin = {k: (se3.inverse(nbrs[k].T_world), nbrs[k].seq) for k in posed}
        lin[self.node_id] = (se3.inverse(self.pose.state.T_world_cam), -1)
        cams = {k: self.cameras.get(k) for k in posed}
        cams[self.node_id] = self.cam
        try:
            scope, L, eta, _ = factor_math.linearize_factor(cams, frames, {k: v[0] for k, v in lin.items()},
                                                    self.config.wand_length_m, self.config.sigma_px)
        except (factor_math.FactorError, np.linalg.LinAlgError):
            self.count("factor_failures")
            return None
        self.count("factors_made")
        # stored as it is counted (memory_bytes), in float32; the messages are computed in float64
        return Factor(scope, L.astype(np.float32), eta.astype(np.float32), {k: lin[k] for k in scope})

    def _take(self, T_cw: np.ndarray, info_cw: np.ndarray) -> None:
        self.pose.take_factor_pose(T_cw, info_cw)
        self.on_moved()

    def on_factor(self, msg: wire.FactorMsg) -> None:
        """A factor's diagonal block for this node's pose and its gradient at the epoch's start."""
        st = self.state
        if not st.active:
            return
        if msg.reference != self.pose.reference:
            self.count("factor_other_reference")
            return
        for e in msg.entries:
            if e.target != self.node_id:
                continue
            T_lin = st.lin_hist.get(e.seq)
            if T_lin is None:
                self.count("factor_unknown_pose")  # linearised at a pose this node no longer remembers
                continue
            st.diag[msg.sender] = e.info
            st.grads[msg.sender] = Gradient(0, e.eta, T_lin, e.seq)

    # -- the iteration ------------------------------------------------------------------------------------
    def _trial(self, T_lin: np.ndarray) -> np.ndarray:
        """This pose's trial point as a displacement from T_lin (T_cam_world; left perturbation)."""
        st = self.state
        T_now = se3.inverse(self.pose.state.T_world_cam) if st.base is None else se3.exp(st.x) @ st.base
        return se3.log(T_now @ se3.inverse(T_lin))

    def _factor_step(self, k: int) -> list[Output]:
        """Iteration k's start: the factor's gradient on each pose of its scope, at their trial points (the
        factor relinearised first, at iteration 0)."""
        st = self.state
        if k == 0:
            self._expire_pending()
            st.factor = self.linearize()
            st.trial.clear()
        if st.factor is None:
            return []
        f = st.factor
        xi = np.zeros(6 * len(f.scope))
        for j, g in enumerate(f.scope):
            got = st.trial.get(g)
            if g == self.node_id:
                xi[6 * j:6 * j + 6] = self._trial(f.lin[g][0])
            elif got is not None:
                xi[6 * j:6 * j + 6] = got[1]
        grad = f.eta.astype(float) - f.info.astype(float) @ xi
        out: list[Output] = []
        ref = self.pose.reference
        for j, g in enumerate(f.scope):
            s = slice(6 * j, 6 * j + 6)
            if g == self.node_id:
                if k == 0:
                    st.diag[g] = f.info[s, s].astype(float)
                if g in st.diag:
                    st.grads[g] = Gradient(k, grad[s], f.lin[g][0], -1)
            else:
                if k == 0:
                    msg = wire.FactorMsg(self.node_id, ref, (wire.FactorEntry(g, f.lin[g][1], f.info[s, s], grad[s]),))
                else:
                    msg = wire.SolveStepMsg(ref, f.lin[g][1], k, 1, grad[s])
                out.append(Unicast(g, wire.encode(msg), "factor"))
        return out

    def on_solve_step(self, msg: wire.SolveStepMsg, src: int, t_s: float) -> list[Output]:
        """A step from neighbour `src` (the link's source: the message is a unicast to this node)."""
        st = self.state
        if not st.active:
            return []
        if msg.reference != self.pose.reference:
            self.count("factor_other_reference")
            return []
        if msg.kind == 0:  # a pose's trial point, for this node's factor
            lin = st.factor.lin.get(src) if st.factor is not None else None
            got = st.trial.get(src)
            if lin is not None and lin[1] == msg.seq and (got is None or msg.iteration >= got[0]):
                st.trial[src] = (msg.iteration, msg.vec)
            return []
        got = st.grads.get(src)
        T_lin = st.lin_hist.get(msg.seq)
        if T_lin is None:
            self.count("factor_unknown_pose")
        elif src in st.diag and (got is None or msg.iteration >= got.iteration):
            st.grads[src] = Gradient(msg.iteration, msg.vec, T_lin, msg.seq)
            return self._pose_step_when_heard(t_s)
        return []

    def _pose_step_when_heard(self, t_s: float) -> list[Output]:
        """The pose's step of this iteration as soon as every factor's gradient for it is in, not at its half-round:
        its trial points then have the most time to reach the factors before their next step (on a busy daemon a
        message can take a good part of the half-round). Iteration 0 waits for its half-round: which factors take
        part is known only then."""
        st = self.state
        dt = self.fc.cheb_interval_s
        r = _round(t_s, dt)
        k = int(r % self.fc.cheb_iterations)
        if (k == 0 or _round(st.t_factor_s, dt) != r or _round(st.t_pose_s, dt, 0.5) >= r or st.base is None
                or any((g := st.grads.get(f)) is None or g.iteration != k for f in st.diag)):
            return []
        st.t_pose_s = (r + 0.75) * dt  # within pose round r: the tick at its half-round finds it done
        return self._pose_step(k, t_s)

    def _pose_step(self, k: int, t_s: float) -> list[Output]:
        """Iteration k's middle: the pose's Chebyshev step on the summed gradient, then its trial point to each
        factor; at the epoch's last iteration the pose moves there instead, once the reference's world motion has
        come (the reference sends it)."""
        st = self.state
        last = k == self.fc.cheb_iterations - 1
        if not st.diag or (k > 0 and st.base is None):
            if last:
                self._epoch_end()
            return []
        D = sum(st.diag.values()) + 1e-6 * np.eye(6)
        r = sum((v.g for v in st.grads.values()), np.zeros(6))
        try:
            z = np.linalg.solve(D, r)
        except np.linalg.LinAlgError:
            self.count("factor_failures")
            self._epoch_end()
            return []
        if k == 0:
            st.base = se3.inverse(self.pose.state.T_world_cam)
            st.x = np.zeros(6)
            st.heard = [0, 0]
        st.heard[0] += sum(1 for f in st.diag if (g := st.grads.get(f)) is not None and g.iteration == k)
        st.heard[1] += len(st.diag)
        st.d, st.rho = factor_math.chebyshev_step(k, z, st.d, st.rho, self.fc.lambda_min, self.fc.lambda_max)
        st.x = st.x + st.d
        if last:
            T_new = se3.exp(st.x) @ st.base
            heard, expected = st.heard
            out: list[Output] = []
            epoch = self.epoch(t_s)[0] & 0xFFFF
            st.links = self._links()
            if self.pose.is_reference:
                # the rigid motion of the world that takes the reference back: T_new · W = base; none when the
                # reference itself missed gradients (its iterate, and so W, carries the stale residuals: it keeps
                # its place, as a pose that missed them keeps its own)
                w = se3.log(se3.inverse(st.base) @ se3.exp(-st.x) @ st.base)
                if heard < (1.0 - self.fc.max_missing) * expected:
                    self.count("factor_gauge_stale")
                    w = np.zeros(6)
                if np.isfinite(w).all():
                    out = self.on_gauge(wire.GaugeMsg(self.node_id, self.node_id, epoch, w))
            elif heard < (1.0 - self.fc.max_missing) * expected:
                self._move(T_new, st.base, D, True)
            else:
                st.pending = PendingStep(epoch, T_new, st.base, D)
                if epoch in st.gauges:  # the gauge came first (a body whose ticks lag)
                    self._apply_gauge(epoch)
            self._epoch_end()
            return out
        out = []
        ref = self.pose.reference
        for f, g in st.grads.items():
            if f != self.node_id:
                msg = wire.SolveStepMsg(ref, g.seq, k, 0, self._trial(g.T_lin))
                out.append(Unicast(f, wire.encode(msg), "factor"))
        return out

    def _epoch_end(self) -> None:
        """The pose's epoch ends: its preconditioner, gradients and iterate are forgotten."""
        st = self.state
        st.diag.clear()
        st.grads.clear()
        st.base = None

    def _move(self, T_new: np.ndarray, T_base: np.ndarray, D: np.ndarray, incomplete: bool) -> None:
        """The epoch's step: the pose moves from T_base to T_new (T_cam_world), shortened to the trust region,
        unless it missed gradients, the step is not finite, or another source moved the pose farther from T_base
        than one step could in the epoch (a resection replaced by the pose graph): the step was computed at a
        pose the node no longer holds, and taking it would put that pose back."""
        step_max_rad = math.radians(self.fc.step_max_deg)
        held_m, held_rad = se3.distance(self.pose.state.T_world_cam, se3.inverse(T_base))
        if incomplete:
            self.count("factor_steps_incomplete")  # lost messages: the residuals were stale
        elif not np.isfinite(T_new).all():
            self.count("factor_steps_refused")
        elif held_m > self.fc.step_max_m or held_rad > step_max_rad:
            self.count("factor_steps_stale")
        else:
            moved_m, moved_rad = se3.distance(se3.inverse(T_new), se3.inverse(T_base))
            a = min(1.0, self.fc.step_max_m / max(moved_m, 1e-12), step_max_rad / max(moved_rad, 1e-12))
            if a < 1.0:
                self.count("factor_steps_shortened")
                T_new = se3.exp(a * se3.log(T_new @ se3.inverse(T_base))) @ T_base
            self._take(T_new, D)
        self.pose.publish_factor_pose()

    # -- the free gauge -------------------------------------------------------------------------------
    def _links(self) -> set[int]:
        """The nodes this one exchanged the solve's messages with: its factor's scope and its pose's factors."""
        st = self.state
        scope = set(st.factor.scope) if st.factor is not None else set()
        return (scope | set(st.grads)) - {self.node_id}

    def on_gauge(self, msg: wire.GaugeMsg) -> list[Output]:
        st = self.state
        if not st.active:
            return []
        if msg.reference != self.pose.reference:
            self.count("gauge_other_reference")
            return []
        if msg.epoch in st.gauges:
            return []  # relayed to this node by another path
        st.gauges[msg.epoch] = np.asarray(msg.w, dtype=float)
        for e in sorted(st.gauges, key=lambda e: (msg.epoch - e) & 0xFFFF)[4:]:
            del st.gauges[e]
        if st.pending is not None and st.pending.epoch == msg.epoch:
            self._apply_gauge(msg.epoch)
        relay = wire.encode(wire.GaugeMsg(self.node_id, msg.reference, msg.epoch, msg.w))
        return [Unicast(k, relay, "gauge") for k in sorted((st.links | self._links()) - {msg.sender})]

    def _apply_gauge(self, epoch: int) -> None:
        p = self.state.pending
        self.state.pending = None
        self._move(p.T_new @ se3.exp(self.state.gauges[epoch]), p.T_base, p.D, False)

    def _expire_pending(self) -> None:
        """A new epoch starts: a step still waiting for its gauge is dropped (the pose stays)."""
        if self.state.pending is not None:
            self.count("factor_gauge_missing")
            self.state.pending = None

    # -- reporting ------------------------------------------------------------------------------------
    def memory_bytes(self) -> int:
        st = self.state
        # a diagonal block with its gradient is counted as a message, a trial point as a pose
        msgs = len(st.diag)
        poses = len(st.lin_hist) + len(st.trial) + len(st.gauges)
        if st.pending is not None:  # a step waiting for its gauge: two poses and a block, as a message
            poses, msgs = poses + 2, msgs + 1
        n = msgs * MSG_BYTES + poses * POSE_BYTES
        if st.factor is not None:  # over n poses: 6n(6n + 1)/2 + 6n numbers, and the n poses
            n_s = len(st.factor.scope)
            n += 4 * (3 * n_s * (6 * n_s + 1) + 6 * n_s) + POSE_BYTES * n_s
        return n
