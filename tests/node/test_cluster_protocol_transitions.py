"""Deterministic tests of each clustering transition: election tie-break, join, leave, handoff,
fragmentation, merge, two wands, and the table's own consistency. No loss, no jitter unless stated."""

from __future__ import annotations

import pytest

from camnet.errors import ConfigError, InputError
from camnet.node.cluster_harness import LockstepNetwork, role_events, transfers
from camnet.node.cluster_messages import (
    Elect,
    Handoff,
    HandoffAck,
    HeadAnnounce,
    Heartbeat,
    Join,
    JoinAck,
    JoinNack,
    Leave,
    Merge,
)
from camnet.node.clustering import (
    ACTIONS,
    GUARDS,
    TRANSITIONS,
    ClusterParams,
    ClusterProtocol,
    Event,
    RoleChanged,
    Send,
    State,
    StateReceived,
    StateTransferDone,
)

P = ClusterParams(elect_jitter_s=0.0)


def full(ids):
    return {i: set(ids) - {i} for i in ids}


def run(net, seeing, steps):
    for _ in range(steps):
        net.step(seeing)


def sends(outputs, cls):
    return [o for o in outputs if isinstance(o, Send) and isinstance(o.msg, cls)]


def payload_of(node, target):
    return f"state of {node} for {target}".encode()


# --------------------------------------------------------------------------------------------------
# Election


def test_highest_criterion_becomes_head_and_ties_go_to_the_lowest_id():
    net = LockstepNetwork(full([4, 7, 9, 12]), P)
    run(net, {0: {4: 0.2, 7: 0.9, 9: 0.5, 12: 0.9}}, 10)  # 7 and 12 tie at 0.9: 7 wins
    assert net.clusters(0) == {7: frozenset({4, 9, 12})}
    assert net.violations(0) == []


def test_equal_criteria_elect_the_lowest_id():
    net = LockstepNetwork(full([5, 3, 8]), P)
    run(net, {0: {5: 1.0, 3: 1.0, 8: 1.0}}, 10)
    assert net.clusters(0) == {3: frozenset({5, 8})}


def test_candidates_that_cannot_hear_the_best_elect_their_own_head():
    # line 0-1-2-3-4 with node 2 best: 1 and 3 join it; 0 and 4 cannot hear it and lead one-node clusters
    line = {i: {j for j in (i - 1, i + 1) if 0 <= j < 5} for i in range(5)}
    net = LockstepNetwork(line, P)
    run(net, {0: {0: 0.1, 1: 0.5, 2: 0.9, 3: 0.3, 4: 0.2}}, 20)
    assert net.clusters(0) == {2: frozenset({1, 3}), 0: frozenset(), 4: frozenset()}


# --------------------------------------------------------------------------------------------------
# Join / leave


def test_a_node_that_starts_seeing_joins_the_head_it_has_heard_without_an_election():
    net = LockstepNetwork(full([0, 1, 2]), P)
    run(net, {0: {0: 0.9, 1: 0.5}}, 12)
    assert net.clusters(0) == {0: frozenset({1})}
    rec = net.step({0: {0: 0.9, 1: 0.5, 2: 0.99}})  # better criterion, but a head exists: it joins
    assert [(e.old, e.new) for e in role_events([rec], 2)] == [(State.IDLE, State.JOINING)]
    assert [o.to for o in sends(rec.outputs[2], Join)] == [0]
    run(net, {0: {0: 0.9, 1: 0.5, 2: 0.99}}, 6)
    assert net.clusters(0) == {0: frozenset({1, 2})}
    assert net.nodes[0].view(0).members == {1, 2}


def test_head_acknowledges_joins_and_lists_members_in_heartbeats():
    head = ClusterProtocol(1, P)
    head.on_detect(0, 0.9, 0.0)
    out = head.on_tick(0.2)  # election round over, nobody else heard
    assert head.state(0) is State.HEAD and sends(out, HeadAnnounce)
    out = head.on_message(Join(5, 0, 1, 0.3), 0.21)
    assert [(s.to, s.msg) for s in sends(out, JoinAck)] == [(5, JoinAck(1, 0, 5, 0))]
    assert head.on_message(Join(5, 0, 1, 0.3, refresh=True), 0.22) == []  # a lease refresh is not answered
    head.on_detect(0, 0.9, 0.3)
    beats = sends(head.on_tick(0.45), Heartbeat)
    assert [b.msg.members for b in beats] == [(5,)]


def test_a_member_that_loses_the_wand_sends_leave_and_the_head_drops_it():
    net = LockstepNetwork(full([0, 1, 2]), P)
    seeing = {0: {0: 0.9, 1: 0.5, 2: 0.4}}
    run(net, seeing, 12)
    assert net.clusters(0) == {0: frozenset({1, 2})}
    rec = net.step({0: {0: 0.9, 1: 0.5}})
    assert net.nodes[2].state(0) is State.IDLE
    assert [(s.to, s.msg) for s in sends(rec.outputs[2], Leave)] == [(0, Leave(2, 0, 0))]
    net.step({0: {0: 0.9, 1: 0.5}})
    assert net.nodes[0].view(0).members == {1}


def test_full_head_refuses_and_the_refused_node_starts_an_election():
    head = ClusterProtocol(1, ClusterParams(elect_jitter_s=0.0, max_members=1))
    head.on_detect(0, 0.9, 0.0)
    head.on_tick(0.2)
    head.on_message(Join(5, 0, 1, 0.3), 0.21)
    out = head.on_message(Join(6, 0, 1, 0.3), 0.22)
    assert [s.msg for s in sends(out, JoinNack)] == [JoinNack(1, 0, 6)]
    joiner = ClusterProtocol(6, P)
    joiner.on_message(HeadAnnounce(1, 0, 0, 0.9, 1), 0.0)
    joiner.on_detect(0, 0.3, 0.01)
    assert joiner.state(0) is State.JOINING
    out = joiner.on_message(JoinNack(1, 0, 6), 0.05)
    assert joiner.state(0) is State.CANDIDATE and sends(out, Elect)


def test_a_full_head_is_neither_joined_nor_merged_into():
    params = ClusterParams(elect_jitter_s=0.0, max_members=1)
    c = ClusterProtocol(6, params)
    c.on_detect(0, 0.3, 0.0)
    c.on_message(Heartbeat(1, 0, 0, 0.9, (5,)), 0.01)  # better head, but full
    assert c.state(0) is State.CANDIDATE
    c.on_message(Heartbeat(2, 0, 0, 0.1, ()), 0.02)  # a head with room
    assert c.state(0) is State.JOINING and c.view(0).head_id == 2
    h = ClusterProtocol(7, params)
    h.on_detect(0, 0.5, 0.0)
    h.on_tick(0.2)
    h.on_message(Heartbeat(1, 0, 0, 0.9, (5,)), 0.21)
    assert h.state(0) is State.HEAD  # stays: the better head has no room for it
    h.on_message(HeadAnnounce(1, 0, 0, 0.9, 0), 0.22)
    assert h.state(0) is State.MERGING
    c2 = ClusterProtocol(5, params)
    c2.on_detect(0, 0.3, 0.0)
    c2.on_message(Heartbeat(1, 0, 0, 0.9, (5,)), 0.01)  # full, but it lists me: there is room for me
    assert c2.state(0) is State.JOINING


def test_a_full_head_refuses_a_merge_and_the_yielding_head_stays_head():
    params = ClusterParams(elect_jitter_s=0.0, max_members=1)
    w = ClusterProtocol(1, params)
    w.on_detect(0, 0.9, 0.0)
    w.on_tick(0.2)
    w.on_message(Join(5, 0, 1, 0.3), 0.21)  # now full
    loser = ClusterProtocol(7, params)
    loser.on_detect(0, 0.5, 0.0)
    loser.on_tick(0.2)
    [merge] = [s.msg for s in sends(loser.on_message(HeadAnnounce(1, 0, 0, 0.9, 0), 0.22), Merge)]
    assert loser.state(0) is State.MERGING
    out = w.on_message(merge, 0.23)
    assert [(s.to, s.msg) for s in sends(out, JoinNack)] == [(7, JoinNack(1, 0, 7))]
    assert w.view(0).members == {5} and not [o for o in out if isinstance(o, StateReceived)]
    out = loser.on_message(JoinNack(1, 0, 7), 0.24)
    assert loser.state(0) is State.HEAD and sends(out, HeadAnnounce)
    assert StateTransferDone(0, "merge", 1, False) in out


def test_a_head_listed_by_another_head_refuses_the_listing():
    h = ClusterProtocol(7, P)
    h.on_detect(0, 0.95, 0.0)
    h.on_tick(0.2)
    out = h.on_message(Heartbeat(1, 0, 0, 0.5, (7,)), 0.3)  # a worse head still lists me
    assert h.state(0) is State.HEAD
    assert [(s.to, s.msg) for s in sends(out, Leave)] == [(1, Leave(7, 0, 1))] and sends(out, HeadAnnounce)


def test_join_is_retried_then_abandoned_for_an_election():
    p = ClusterProtocol(3, P)
    p.on_message(HeadAnnounce(1, 0, 0, 0.9, 0), 0.0)
    p.on_detect(0, 0.5, 0.0)
    joins = 1
    t = 0.0
    while p.state(0) is State.JOINING:
        t += 0.05
        p.on_detect(0, 0.5, t)
        joins += len(sends(p.on_tick(t), Join))
    assert joins == P.join_retries and p.state(0) is State.CANDIDATE
    # each retry fires at the first 50 ms tick at or after its deadline
    assert P.join_retries * P.join_retry_s - 1e-9 <= t <= P.join_retries * (P.join_retry_s + 0.05) + 1e-9


# --------------------------------------------------------------------------------------------------
# Handoff


def test_head_that_loses_the_wand_hands_role_and_state_to_its_best_member():
    net = LockstepNetwork(full([0, 1, 2, 3]), P, state_provider=payload_of)
    run(net, {0: {0: 0.9, 1: 0.3, 2: 0.7, 3: 0.5}}, 12)
    assert net.clusters(0) == {0: frozenset({1, 2, 3})}
    rec = net.step({0: {1: 0.3, 2: 0.7, 3: 0.5}})
    assert net.nodes[0].state(0) is State.HANDING_OFF
    assert [(s.msg.dst_id, s.msg.epoch, s.msg.payload) for s in sends(rec.outputs[0], Handoff)] == [
        (2, 1, payload_of(0, 0))]
    run(net, {0: {1: 0.3, 2: 0.7, 3: 0.5}}, 6)
    assert net.clusters(0) == {2: frozenset({1, 3})}
    assert net.nodes[0].state(0) is State.IDLE
    assert net.nodes[2].view(0).epoch == 1
    assert net.nodes[1].view(0).epoch == net.nodes[3].view(0).epoch == 1  # members learn the new epoch
    got = [(i, o) for _, i, o in transfers(net.log)]
    assert (2, StateReceived(0, 0, "handoff", payload_of(0, 0))) in got
    assert (0, StateTransferDone(0, "handoff", 2, True)) in got
    assert [(e.old, e.new) for e in role_events(net.log, 0)][-2:] == [(State.HEAD, State.HANDING_OFF),
                                                                      (State.HANDING_OFF, State.IDLE)]


def test_head_with_no_members_dissolves_when_it_loses_the_wand():
    net = LockstepNetwork(full([0, 1]), P)
    run(net, {0: {0: 0.9}}, 6)
    rec = net.step({0: {}})
    assert net.nodes[0].state(0) is State.IDLE and not sends(rec.outputs.get(0, []), Handoff)


def _head_with_members(members):
    head = ClusterProtocol(1, P, state_provider=lambda tid: b"S")
    head.on_detect(0, 0.9, 0.0)
    head.on_tick(0.2)
    for m, crit in members.items():
        head.on_message(Join(m, 0, 1, crit), 0.21)
    return head


def test_handoff_moves_to_the_next_member_when_the_chosen_one_refuses():
    head = _head_with_members({7: 0.8, 8: 0.6})
    out = head.on_lost(0, 0.3)
    assert [s.msg.dst_id for s in sends(out, Handoff)] == [7]
    first = sends(out, Handoff)[0].msg.transfer_id
    out = head.on_message(Leave(7, 0, 1), 0.31)  # 7 lost the wand meanwhile and refuses
    [second] = [s.msg for s in sends(out, Handoff)]
    assert second.dst_id == 8 and second.transfer_id != first
    head.on_message(HandoffAck(7, 0, 1, first), 0.33)  # a late ack for the old transfer is not taken
    assert head.state(0) is State.HANDING_OFF
    out = head.on_message(HandoffAck(8, 0, 1, second.transfer_id), 0.35)
    assert head.state(0) is State.IDLE
    assert [o for o in out if isinstance(o, StateTransferDone)] == [StateTransferDone(0, "handoff", 8, True)]


def test_unanswered_handoff_is_retried_then_given_up():
    head = _head_with_members({7: 0.8})
    n = len(sends(head.on_lost(0, 0.3), Handoff))
    t, done = 0.3, []
    while head.state(0) is State.HANDING_OFF:
        t += 0.05
        out = head.on_tick(t)
        n += len(sends(out, Handoff))
        done += [o for o in out if isinstance(o, StateTransferDone)]
    assert n == P.handoff_retries
    assert done == [StateTransferDone(0, "handoff", 7, False)]


def test_a_member_named_in_a_handoff_takes_over_and_acknowledges():
    m = ClusterProtocol(7, P)
    m.on_message(HeadAnnounce(1, 0, 4, 0.9, 0), 0.0)
    m.on_detect(0, 0.8, 0.0)
    m.on_message(JoinAck(1, 0, 7, 4), 0.05)
    assert m.state(0) is State.MEMBER and m.head_of(0) == 1
    out = m.on_message(Handoff(1, 0, 7, 5, 42, b"xyz"), 0.1)
    assert m.state(0) is State.HEAD and m.view(0).epoch == 5
    assert StateReceived(0, 1, "handoff", b"xyz") in out
    assert [(s.to, s.msg) for s in sends(out, HandoffAck)] == [(1, HandoffAck(7, 0, 1, 42))]
    out = m.on_message(Handoff(1, 0, 7, 5, 42, b"xyz"), 0.12)  # duplicate (ack lost): re-acked only
    assert not [o for o in out if isinstance(o, StateReceived)]
    assert [(s.to, s.msg) for s in sends(out, HandoffAck)] == [(1, HandoffAck(7, 0, 1, 42))]


def test_a_node_that_does_not_see_the_wand_refuses_a_handoff():
    p = ClusterProtocol(7, P)
    out = p.on_message(Handoff(1, 0, 7, 1, 1, b""), 0.0)
    assert p.state(0) is State.IDLE and [s.msg for s in sends(out, Leave)] == [Leave(7, 0, 1)]


# --------------------------------------------------------------------------------------------------
# Fragmentation and merge


def test_members_that_cannot_hear_the_new_head_form_their_own_cluster():
    # 0 - 1 - 2: head 1 hands off to 0 (better than 2); 2 cannot hear 0 and forms its own cluster
    line = {0: {1}, 1: {0, 2}, 2: {1}}
    net = LockstepNetwork(line, P)
    run(net, {0: {0: 0.6, 1: 0.9, 2: 0.4}}, 12)
    assert net.clusters(0) == {1: frozenset({0, 2})}
    run(net, {0: {0: 0.6, 2: 0.4}}, 30)
    assert net.clusters(0) == {0: frozenset(), 2: frozenset()}
    assert [e.new for e in role_events(net.log, 2)][-3:] == [State.JOINING, State.CANDIDATE, State.HEAD]
    assert net.violations(0) == []


def test_a_member_whose_head_falls_silent_re_elects_after_head_silent_s():
    net = LockstepNetwork(full([0, 1, 2]), P)
    seeing = {0: {0: 0.9, 1: 0.5, 2: 0.4}}
    run(net, seeing, 12)
    net.set_neighbours({0: set(), 1: {2}, 2: {1}})  # the head's radio goes away
    t_cut = net.t_s
    while net.nodes[1].state(0) is State.MEMBER:
        net.step(seeing)
    assert net.t_s - t_cut == pytest.approx(P.head_silent_s, abs=P.heartbeat_s + 2 * net.dt_s)
    run(net, seeing, 12)
    assert net.clusters(0) == {0: frozenset(), 1: frozenset({2})}


def test_two_clusters_whose_heads_come_within_range_merge_into_the_better_ranked():
    net = LockstepNetwork({0: {1}, 1: {0}, 2: {3}, 3: {2}}, P, state_provider=payload_of)
    seeing = {0: {0: 0.5, 1: 0.4, 2: 0.8, 3: 0.3}}
    run(net, seeing, 12)
    assert net.clusters(0) == {0: frozenset({1}), 2: frozenset({3})}
    net.set_neighbours(full([0, 1, 2, 3]))  # e.g. an obstacle between the groups is gone
    run(net, seeing, 20)
    assert net.clusters(0) == {2: frozenset({0, 1, 3})}
    got = [(i, o) for _, i, o in transfers(net.log)]
    assert (2, StateReceived(0, 0, "merge", payload_of(0, 0))) in got
    assert (0, StateTransferDone(0, "merge", 2, True)) in got
    assert net.violations(0) == []


# --------------------------------------------------------------------------------------------------
# Several wands


def test_two_wands_get_separate_cluster_sets_and_nothing_is_mixed():
    net = LockstepNetwork(full(range(6)), P)
    both = {0: {0: 0.9, 1: 0.5, 2: 0.4}, 1: {2: 0.3, 3: 0.8, 4: 0.6}}
    run(net, both, 12)
    assert net.clusters(0) == {0: frozenset({1, 2})}
    assert net.clusters(1) == {3: frozenset({2, 4})}
    assert net.nodes[2].head_of(0) == 0 and net.nodes[2].head_of(1) == 3
    run(net, {0: both[0]}, 12)  # wand 1 gone everywhere: wand 0's cluster is untouched
    assert net.clusters(0) == {0: frozenset({1, 2})} and net.clusters(1) == {}
    assert [e for e in role_events(net.log[12:], 2) if e.target_id == 0] == []


def test_messages_for_one_target_never_change_another_targets_state():
    p = ClusterProtocol(5, P)
    p.on_detect(0, 0.5, 0.0)
    p.on_detect(1, 0.5, 0.0)
    out = p.on_message(HeadAnnounce(2, 1, 0, 0.9, 0), 0.01)
    assert p.state(1) is State.JOINING and p.state(0) is State.CANDIDATE
    assert all(o.msg.target_id == 1 for o in out if isinstance(o, Send))


# --------------------------------------------------------------------------------------------------
# Robustness of the interface


def test_weak_link_messages_build_nothing_but_leave_is_honoured():
    p = ClusterProtocol(5, P)
    p.on_detect(0, 0.5, 0.0)
    assert p.on_message(HeadAnnounce(2, 0, 0, 0.9, 0), 0.01, link_ok=False) == []
    assert p.state(0) is State.CANDIDATE and p.dropped["weak_link"] == 1
    head = _head_with_members({7: 0.8})
    head.on_message(Leave(7, 0, 1), 0.3, link_ok=False)
    assert head.view(0).members == frozenset()


def test_malformed_frames_are_counted_and_dropped():
    p = ClusterProtocol(5, P)
    assert p.on_bytes(b"\x26\x00", 0.0) == [] and p.on_bytes(b"\x99" * 8, 0.0) == []
    assert p.dropped["malformed"] == 2


def test_no_detection_for_lost_after_s_counts_as_lost():
    p = ClusterProtocol(5, P)
    p.on_detect(0, 0.5, 0.0)
    p.on_tick(P.lost_after_s - 0.01)
    assert p.state(0) is State.HEAD  # alone: elected itself after elect_s
    out = p.on_tick(P.lost_after_s + 0.01)
    assert p.state(0) is State.IDLE
    assert [(o.old, o.new) for o in out if isinstance(o, RoleChanged)] == [(State.HEAD, State.IDLE)]


def test_bad_inputs_raise_clear_errors():
    p = ClusterProtocol(5, P)
    p.on_tick(1.0)
    with pytest.raises(InputError, match="backwards"):
        p.on_tick(0.5)
    with pytest.raises(InputError, match="criterion"):
        p.on_detect(0, float("nan"), 1.0)
    with pytest.raises(InputError, match="target_id"):
        p.on_detect(300, 0.5, 1.0)
    with pytest.raises(InputError, match="node_id"):
        ClusterProtocol(-1)
    with pytest.raises(ConfigError, match=r"clustering\.heartbeat_s"):
        ClusterParams(heartbeat_s=0)
    with pytest.raises(ConfigError, match="head_silent_s"):
        ClusterParams(heartbeat_s=1.0, head_silent_s=0.5)
    with pytest.raises(ConfigError, match="unknown key"):
        ClusterParams.from_mapping({"hearbeat_s": 0.1})
    assert ClusterParams.from_mapping({"heartbeat_s": 0.1}).heartbeat_s == 0.1


def test_the_same_seed_gives_the_same_run():
    def trace(seed):
        net = LockstepNetwork(full(range(6)), loss=0.2, seed=seed)
        run(net, {0: {i: 0.5 for i in range(6)}}, 30)
        return [(r.t_s, sorted(r.sent.items())) for r in net.log], net.clusters(0)

    assert trace(3) == trace(3)


# --------------------------------------------------------------------------------------------------
# The table itself


def test_every_guard_and_action_exists_and_is_documented():
    proto = ClusterProtocol(1)
    for row in TRANSITIONS:
        if row.guard:
            assert row.guard in GUARDS and callable(getattr(proto, "_g_" + row.guard))
        if row.action:
            assert row.action in ACTIONS and callable(getattr(proto, "_a_" + row.action))
    assert {r.guard for r in TRANSITIONS if r.guard} == set(GUARDS)
    assert {r.action for r in TRANSITIONS if r.action} == set(ACTIONS)


def test_no_row_is_shadowed_by_an_unguarded_row_before_it():
    seen_unguarded = set()
    for row in TRANSITIONS:
        key = (row.state, row.event)
        assert key not in seen_unguarded, f"row {row} can never run"
        if row.guard is None:
            seen_unguarded.add(key)


def test_every_state_is_reachable_and_every_seeing_state_handles_lost():
    reach, frontier = {State.IDLE}, [State.IDLE]
    while frontier:
        s = frontier.pop()
        for row in TRANSITIONS:
            if row.state is s and row.next not in reach:
                reach.add(row.next)
                frontier.append(row.next)
    assert reach == set(State)
    for s in (State.CANDIDATE, State.JOINING, State.MEMBER, State.HEAD, State.MERGING):
        rows = [r for r in TRANSITIONS if r.state is s and r.event is Event.LOST]
        assert rows and rows[-1].guard is None and all(r.next not in (State.HEAD, State.MEMBER) for r in rows)
