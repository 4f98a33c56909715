"""Protocol invariants over random unit-disk topologies and wand trajectories, with message loss.

Each example: 3–12 cameras in the unit square, radio range 0.2–0.7, one or two wands on smooth random
walks of 1–5 s at 0.2–1 unit/s (a camera sees a wand within its sensing radius 0.15–0.6, with optional
detector flicker: a 5 % chance of missing a frame), 0–30 % independent
loss per receiver per frame, 50 ms lock-step, one step of latency plus up to 0–2 extra steps per
delivery (which reorders frames). After the walk the wands stop and
the loss goes on. Checked at every step:

* a member's head is a one-hop neighbour; no node is in two clusters of one wand; only cameras that
  see a wand are candidate/joining/member/head/merging for it;
* a head that loses the wand hands off in the same step (HANDOFF sent) when it has members, else
  dissolves; a handoff confirmed to the old head was delivered, with its payload, to the new head;
* a member follows a head that stopped being head for at most head_silent_s + 2 steps, and a head
  lists a node that does not follow it for at most member_timeout_s + heartbeat_s + 2 steps (both
  + the extra delivery delay);

and, once the wands stop, every connected group of cameras that see a wand is covered by clusters
(each camera head or member, at least one head per group) within LIVENESS_S. That bound is 5 s
(100 steps): over 4000 worlds of this generator the worst was 45 steps (2.25 s), at 30 % loss;
p99 19 steps (tests/bench/bench_cluster_coverage.py).
"""

from __future__ import annotations

import dataclasses
import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from camnet.node.cluster_harness import LockstepNetwork, components, steps_for, transfers, unit_disk_graph
from camnet.node.clustering import (
    ClusterParams,
    RoleChanged,
    Send,
    State,
    StateReceived,
    StateTransferDone,
)

DT_S = 0.05
LIVENESS_S = 5.0
PARAMS = ClusterParams()

@st.composite
def worlds(draw):
    """Sizes, ranges, speed, loss from hypothesis; camera positions and the wands' smooth random walks
    (velocity with random turns, bounced off the walls) from a drawn seed, so walks cross many views."""
    import random

    n = draw(st.integers(3, 12))
    n_steps = draw(st.integers(20, 100))
    speed = draw(st.floats(0.2, 1.0))  # unit square per second
    rng = random.Random(draw(st.integers(0, 2**32 - 1)))
    points = [(rng.random(), rng.random()) for _ in range(n)]
    walks = []
    for _ in range(2):
        x, y, heading = rng.random(), rng.random(), rng.uniform(0, 2 * math.pi)
        walk = []
        for _ in range(n_steps):
            heading += rng.gauss(0.0, 0.6)
            x, y = x + speed * DT_S * math.cos(heading), y + speed * DT_S * math.sin(heading)
            if not 0.0 <= x <= 1.0:
                x, heading = min(1.0, max(0.0, x)), math.pi - heading
            if not 0.0 <= y <= 1.0:
                y, heading = min(1.0, max(0.0, y)), -heading
            walk.append((x, y))
        walks.append(walk)
    return {
        "points": points,
        "radio_range": draw(st.floats(0.2, 0.7)),
        "sense_range": draw(st.floats(0.15, 0.6)),
        "n_wands": draw(st.integers(1, 2)),
        "walks": walks,
        "flicker": draw(st.sampled_from([0.0, 0.05])),
        "loss": draw(st.sampled_from([0.0, 0.1, 0.2, 0.3])),
        "max_extra_delay_steps": draw(st.sampled_from([0, 0, 1, 2])),
        "max_members": draw(st.sampled_from([64, 64, 64, 2])),  # 2: full clusters, refusals
        "seed": draw(st.integers(0, 2**20)),
    }


def payload(node, target):
    return f"{node}/{target}".encode()


def seeing_at(world, wands, flicker_draws):
    out = {}
    for tid in range(world["n_wands"]):
        wx, wy = wands[tid]
        s = {}
        for i, (x, y) in enumerate(world["points"]):
            d = math.hypot(x - wx, y - wy)
            if d < world["sense_range"] and next(flicker_draws) >= world["flicker"]:
                s[i] = 1.0 - d / world["sense_range"]
        out[tid] = s
    return out


def simulate(world, params=None):
    """Run the walk then the hold phase; return (network, problems, steps to coverage after the stop)."""
    import random

    if params is None:
        params = dataclasses.replace(PARAMS, max_members=world["max_members"])
    nb = unit_disk_graph(world["points"], world["radio_range"])
    net = LockstepNetwork(nb, params, loss=world["loss"], seed=world["seed"], dt_s=DT_S,
                          max_extra_delay_steps=world["max_extra_delay_steps"], state_provider=payload)
    rng = random.Random(world["seed"])
    flicker = iter(lambda: rng.random(), None)
    no_flicker = iter(lambda: 1.0, None)
    problems: list[str] = []
    orphaned: dict[tuple, int] = {}
    stale: dict[tuple, int] = {}
    late = world["max_extra_delay_steps"]  # a beacon can arrive this much later than it was sent
    orphan_cap = steps_for(params.head_silent_s, DT_S) + late + 2
    stale_cap = steps_for(params.member_timeout_s + params.heartbeat_s, DT_S) + late + 2
    hold = steps_for(LIVENESS_S, DT_S)
    covered_after = None

    n_walk = len(world["walks"][0])
    for k in range(n_walk + hold):
        walking = k < n_walk
        wands = [w[min(k, n_walk - 1)] for w in world["walks"]]
        seeing = seeing_at(world, wands, flicker if walking else no_flicker)
        rec = net.step(seeing)
        for tid in seeing:
            problems += [f"t={rec.t_s:.2f}: {v}" for v in net.violations(tid)]
            for (t2, i), before in rec.lost.items():
                if t2 != tid or before.state is not State.HEAD:
                    continue
                now = net.nodes[i].state(tid)
                sent = [o.msg for o in rec.outputs.get(i, [])
                        if isinstance(o, Send) and o.msg.NAME == "HANDOFF" and o.msg.target_id == tid]
                if before.members and not (now is State.HANDING_OFF and len(sent) == 1
                                            and sent[0].dst_id in before.members):
                    problems.append(f"t={rec.t_s:.2f}: head {i} lost wand {tid} with members "
                                    f"{sorted(before.members)} but is {now.value}, sent {sent}")
                if not before.members and now is not State.IDLE:
                    problems.append(f"t={rec.t_s:.2f}: memberless head {i} lost wand {tid}, is {now.value}")
            orphan_pairs = {(i, net.nodes[i].head_of(tid)) for i in net.orphans(tid)}
            stale_pairs = set(net.stale_listings(tid))
            for key_set, store, cap, what in ((orphan_pairs, orphaned, orphan_cap, "orphan"),
                                              (stale_pairs, stale, stale_cap, "stale listing")):
                for key in list(store):
                    if key[0] == tid and key[1:] not in key_set:
                        del store[key]
                for pair in key_set:
                    store[(tid, *pair)] = store.get((tid, *pair), 0) + 1
                    if store[(tid, *pair)] == cap + 1:
                        problems.append(f"t={rec.t_s:.2f}: {what} {pair} for wand {tid} lasted > {cap} steps")
        if not walking and covered_after is None and all(_covered(net, tid) for tid in seeing):
            covered_after = k - n_walk

    received = {(i, o.from_id, o.target_id, o.kind, o.payload) for _, i, o in transfers(net.log)
                if isinstance(o, StateReceived)}
    confirmed = [(t, i, o) for t, i, o in transfers(net.log)
                 if isinstance(o, StateTransferDone) and o.confirmed]
    for t, i, o in confirmed:
        if (o.to_id, i, o.target_id, o.kind, payload(i, o.target_id)) not in received:
            problems.append(f"t={t:.2f}: {o.kind} {i}->{o.to_id} confirmed but never delivered")
    return net, problems, covered_after


def _covered(net, tid):
    if net.unclustered(tid):
        return False
    heads = set(net.clusters(tid))
    return all(comp & heads for comp in components(net.seeing(tid), net.neighbours))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds())
def test_invariants_hold_under_loss_and_every_seeing_group_gets_clustered(world):
    net, problems, covered_after = simulate(world)
    assert problems == []
    assert covered_after is not None, (
        f"not covered {LIVENESS_S} s after the wands stopped: unclustered "
        f"{ {t: sorted(net.unclustered(t)) for t in range(world['n_wands'])} }")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds())
def test_without_loss_the_clusters_settle_and_stop_changing(world):
    world = dict(world, loss=0.0)
    net, problems, covered_after = simulate(world)
    assert problems == [] and covered_after is not None
    last = net.log[-20:]  # the last second of the hold phase
    changes = [(r.t_s, i, o) for r in last for i, outs in r.outputs.items() for o in outs
               if isinstance(o, RoleChanged)]
    assert changes == []
    for tid in range(world["n_wands"]):  # settled: heads of one wand in range of each other only if full
        cl = net.clusters(tid)
        for h in cl:
            for g in net.neighbours[h] & set(cl):
                assert len(cl[h]) >= world["max_members"] or len(cl[g]) >= world["max_members"], (h, g)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds())
def test_two_wands_run_together_exactly_as_each_alone(world):
    """Nothing is mixed between wands: with no loss and no jitter, wand t's clusters evolve identically
    whether or not another wand is in the scene."""
    params = ClusterParams(elect_jitter_s=0.0)
    world = dict(world, loss=0.0, flicker=0.0, n_wands=2)

    def per_target_history(active):
        nb = unit_disk_graph(world["points"], world["radio_range"])
        net = LockstepNetwork(nb, params, dt_s=DT_S)
        hist = {t: [] for t in active}
        for wands in zip(*world["walks"], strict=True):
            seeing = seeing_at(world, wands, iter(lambda: 1.0, None))
            net.step({t: seeing[t] for t in active})
            for t in active:
                hist[t].append(tuple((i, p.state(t), p.head_of(t)) for i, p in sorted(net.nodes.items())))
        return hist

    both = per_target_history([0, 1])
    assert both[0] == per_target_history([0])[0]
    assert both[1] == per_target_history([1])[1]
