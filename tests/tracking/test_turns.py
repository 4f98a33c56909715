"""The cameras' turns over the network (camnet/tracking/turns.py), driven by a small body in the test: the
paper's three cameras, the targets of its scene 4 as priors, every turn token delivered to the others after a
latency (some lost), ticks on the tracker's timer. Asserted against the in-process search (the same turns in one
process) and the token's rules."""

from __future__ import annotations

import contextlib
import heapq

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet import wire
from camnet.brain import Broadcast, HeadCommand, MessageReceived, NeighbourDown, NeighbourUp, Tick
from camnet.errors import ConfigError, WireError
from camnet.tracking.control import PtzLimits, SearchParams, optimise_settings
from camnet.tracking.filters import Gaussian
from camnet.tracking.messages import TurnEntry, TurnMsg
from camnet.tracking.tracker import TargetDetections, TrackerConfig, TrackerNode, TrackWeights
from camnet.tracking.turns import ControlSetup, TurnConfig, Turns
from camnet.tracking.value import Target, ValueModel, ValueParams
from camnet.tracking.views import PtzSetting
from camnet.world.rooms import ucr3_cameras

WIDE = PtzSetting(0.0, np.radians(-35.0), 5.0 / 0.0083)
LIMITS = PtzLimits((-np.pi / 2, np.pi / 2), (np.radians(-80.0), 0.0), (600.0, 6000.0))
LATENCY_S = 0.002


def _targets(weights=(1.0, 1.0, 1.0, 1.0, 1.0)) -> list[Target]:
    pos = [(2.5, 6.5), (4.2, 6.2), (3.5, 8.5), (3.0, 9.5), (7.0, 3.0)]  # the paper's scene 4
    P = np.diag([1.44, 1.44, 0.25, 0.25])
    return [Target(Gaussian(np.array([x, y, 0.0, 0.0]), P), w) for (x, y), w in zip(pos, weights, strict=True)]


def sequential(model, terms, settings, last, rng) -> int:
    return 0 if last is None else (last + 1) % len(model.cameras)


def _setup(**turns) -> ControlSetup:
    cams = ucr3_cameras()
    return ControlSetup(dict(enumerate(cams)), dict.fromkeys(range(3), LIMITS), dict.fromkeys(range(3), WIDE),
                        ValueParams(), SearchParams(), TurnConfig(**turns))


class Net:
    """Three `Turns` parts on a complete graph; tokens delivered after LATENCY_S unless lost or to a node down."""

    def __init__(self, setup: ControlSetup, order=None, loss: float = 0.0, seed: int = 0, clocks=None) -> None:
        kw = {} if order is None else {"order": order}
        self.turns = [Turns(i, setup, np.random.default_rng([i, 9]), clock=None if clocks is None else clocks[i], **kw)
                      for i in range(3)]
        self.present = [{j for j in range(3) if j != i} for i in range(3)]
        self.up = [True] * 3
        self.loss, self.rng = loss, np.random.default_rng(seed)
        self.queue: list = []
        self.seq = 0
        self.commands: dict[int, list[HeadCommand]] = {i: [] for i in range(3)}
        self.sent = 0

    def _out(self, i: int, t_s: float, outs) -> None:
        for o in outs:
            if isinstance(o, HeadCommand):
                self.commands[i].append(o)
                continue
            assert isinstance(o, Broadcast) and o.channel == "t"
            self.sent += 1
            for j in range(3):
                if j != i and self.rng.random() >= self.loss:
                    self.seq += 1
                    heapq.heappush(self.queue, (t_s + LATENCY_S, self.seq, j, o.payload))

    def image(self, cycle: int, targets: list[Target], t_end_s: float, tick_s: float = 0.05) -> None:
        """Image `cycle` at t = cycle s: every live node plans from `targets`, then ticks and tokens to t_end_s."""
        t = float(cycle)
        for i, tu in enumerate(self.turns):
            if self.up[i]:
                self._out(i, t, tu.plan(t, cycle, t, 1.0, targets, self.present[i]))
        t_tick = t + tick_s
        while t < t_end_s:
            if self.queue and self.queue[0][0] <= t_tick:
                t, _, j, payload = heapq.heappop(self.queue)
                if self.up[j]:
                    self._out(j, t, self.turns[j].on_token(wire.decode(payload), t, self.present[j]))
            else:
                t, t_tick = t_tick, t_tick + tick_s
                for i, tu in enumerate(self.turns):
                    if self.up[i]:
                        self._out(i, t, tu.tick(t, self.present[i]))


def test_turns_over_the_network_choose_what_the_same_turns_in_one_process_choose():
    """With the sequential ordering the turns are deterministic: camera 0, 1, 2, 0, ... until the optimum or
    max_turns, each camera's best response given the others'. Over the network every camera then commands
    the setting of the in-process search, once, at the deadline, for the next image."""
    setup = _setup(max_turns=12)
    net = Net(setup, order=sequential)
    net.image(0, _targets(), t_end_s=0.99)
    model = ValueModel(list(setup.cameras.values()), _targets(), setup.value)
    ref = optimise_settings(model, [WIDE] * 3, [LIMITS] * 3, SearchParams(max_turns=12), np.random.default_rng(0),
                            order=sequential, first=0)
    for i in range(3):
        (cmd,) = net.commands[i]
        assert cmd.for_capture_s == 1.0
        got = np.array([cmd.pan_rad, cmd.tilt_rad, cmd.zoom])
        s = ref.settings[i]
        # float32 on the wire: the others' settings differ by ~1e-7, which moves a search's answer where V is flat
        # (within the 1° stopping tolerance, and zoom within 1 %); V itself agrees closely (below)
        np.testing.assert_allclose(got[:2], [s.pan_rad, s.tilt_rad], atol=SearchParams().tol_pan_rad)
        assert got[2] == pytest.approx(s.zoom, rel=0.01)
    turns = sum(t.counters.get("turns", 0) for t in net.turns)
    assert turns == ref.turns
    assert net.turns[0].token.value == pytest.approx(ref.value, rel=1e-5)
    # the token waits at the camera named next; nobody resends after the next holder answered
    last = max(net.turns, key=lambda t: t.token.seq).token
    assert {t.token.seq for t in net.turns} == {last.seq}


def test_the_biased_turns_raise_the_value_and_every_camera_ends_with_the_same_settings():
    setup = _setup()
    net = Net(setup)
    for k in range(3):
        net.image(k, _targets(), t_end_s=k + 0.99)
    model = ValueModel(list(setup.cameras.values()), _targets(), setup.value)
    v_wide = model.value([model.term(i, WIDE) for i in range(3)])
    chosen = [PtzSetting(c[-1].pan_rad, c[-1].tilt_rad, c[-1].zoom) for c in net.commands.values()]
    v = model.value([model.term(i, s) for i, s in enumerate(chosen)])
    assert v > v_wide + 1.0  # at least one good image's worth (tracking saturates at 25 a target: V ≤ 5·25 + 5)
    assert all(len(c) == 3 for c in net.commands.values())  # one command per image
    views = [[(s.pan_rad, s.tilt_rad, s.zoom) for _, s in sorted(t.settings.items())] for t in net.turns]
    assert views[0] == views[1] == views[2]
    # every camera that searched is settled or the image ran out of turns
    assert all(t.counters.get("turns", 0) >= 1 for t in net.turns)


class ReadClock:
    """A node's clock that each reading advances by ``step_s`` from the time of the event it handles: a
    processor that slow makes every turn meet the deadline."""

    def __init__(self, step_s: float) -> None:
        self.t_s, self.step_s, self.reads = 0.0, step_s, 0

    def __call__(self) -> float:
        self.t_s += self.step_s
        self.reads += 1
        return self.t_s


def test_a_node_given_a_clock_ends_its_turns_by_the_deadline_and_still_commands_the_best_it_found():
    setup = _setup()
    clocks = [ReadClock(0.01) for _ in range(3)]
    net = Net(setup, clocks=clocks)
    for k in range(2):
        for c in clocks:
            c.t_s = float(k)  # the image's time; the turns' readings advance it
        net.image(k, _targets(), t_end_s=k + 0.99)
    turns = sum(t.counters.get("turns", 0) for t in net.turns)
    assert turns >= 2 and sum(t.counters.get("turns_cut_at_deadline", 0) for t in net.turns) == turns
    assert all(c.reads > 0 for c in clocks if c is not None)
    assert all(len(c) == 2 for c in net.commands.values())  # every head still commanded once an image
    model = ValueModel(list(setup.cameras.values()), _targets(), setup.value)
    chosen = [PtzSetting(c[-1].pan_rad, c[-1].tilt_rad, c[-1].zoom) for c in net.commands.values()]
    assert model.value([model.term(i, s) for i, s in enumerate(chosen)]) >= model.value(
        [model.term(i, WIDE) for i in range(3)])  # a cut turn keeps the best setting it found


def test_without_loss_no_token_is_repeated_once_its_image_turns_are_over():
    """A token whose image's turns ran out (max_turns or all settled) or whose deadline passed cannot be acted on
    until the next image's posteriors; the next holder then answers within a repeat interval, so a lossless network
    repeats nothing, however long the gap between images."""
    net = Net(_setup(max_turns=4))
    for k in range(4):
        net.image(k, _targets(), t_end_s=k + 0.99)
    assert sum(t.counters.get("turns", 0) for t in net.turns) == 4 * 4
    assert sum(t.counters.get("turn_tokens_resent", 0) for t in net.turns) == 0
    assert net.sent == 4 * 4


def test_lost_tokens_are_resent_and_every_camera_still_commands_its_chosen_setting():
    net = Net(_setup(), loss=0.3, seed=4)
    for k in range(6):
        net.image(k, _targets(), t_end_s=k + 0.99)
    assert sum(t.counters.get("turn_tokens_resent", 0) for t in net.turns) > 0
    assert sum(t.counters.get("turns", 0) for t in net.turns) >= 6 * 3
    for i, t in enumerate(net.turns):
        assert len(net.commands[i]) == 6
        last = net.commands[i][-1]
        s = t.settings[i]
        assert (last.pan_rad, last.tilt_rad, last.zoom) == (s.pan_rad, s.tilt_rad, s.zoom)


def test_a_holder_that_goes_down_loses_the_token_to_the_lowest_other_camera():
    """Sequential turns, four an image: 0, 1, 2, 0, and the token names camera 1, which dies; the others see it
    leave. After lost_s camera 0 takes the token up and the turns go on between cameras 0 and 2."""
    net = Net(_setup(lost_s=1.5, max_turns=4), order=sequential)
    net.image(0, _targets(), t_end_s=0.99)
    assert net.turns[0].token.next == 1 and net.turns[0].counters["turns"] == 2
    net.up[1] = False
    for i in (0, 2):
        net.present[i].discard(1)
    for k in range(1, 4):
        net.image(k, _targets(), t_end_s=k + 0.99)
    assert net.turns[0].counters.get("turn_tokens_taken_up", 0) == 1
    assert net.turns[2].counters.get("turn_tokens_taken_up", 0) == 0
    assert net.turns[2].counters["turns"] >= 2 and net.turns[0].counters["turns"] >= 3
    assert net.turns[0].token.seq == net.turns[2].token.seq and net.turns[0].token.next != 1


def test_a_stale_or_equal_token_is_ignored_and_the_larger_seq_wins():
    setup = _setup()
    tu = Turns(2, setup, np.random.default_rng(0))
    entries = tuple(TurnEntry(i, 0.1 * i, -0.5, 700.0, False) for i in range(3))
    tu.on_token(TurnMsg(0, 5, 0, 1, 1, 3.0, entries), 0.0, {0, 1})
    assert tu.token.seq == 5 and tu.settings[1].pan_rad == pytest.approx(0.1)
    tu.on_token(TurnMsg(1, 4, 0, 2, 2, 3.0, entries), 0.1, {0, 1})
    assert tu.token.seq == 5 and tu.counters["turn_tokens_stale"] == 1
    tu.on_token(TurnMsg(0, 5, 0, 1, 1, 3.0, entries), 0.2, {0, 1})  # the same token again (a resend)
    assert tu.counters["turn_tokens_stale"] == 2
    # a token whose holder has no posteriors yet waits: camera 2 is named but has no plan
    tu.on_token(TurnMsg(1, 6, 0, 2, 2, 3.0, entries), 0.3, {0, 1})
    assert tu.token.seq == 6 and tu.counters.get("turns", 0) == 0
    out = tu.plan(0.4, 0, 0.0, 1.0, _targets(), {0, 1})
    assert tu.token.seq == 7 and tu.token.sender == 2 and len(out) == 1


def test_the_tracker_brain_plans_after_its_rounds_and_its_snapshot_keeps_the_turns():
    """A lone tracker with control: its image's rounds end at once, it takes every turn itself (nobody else is
    present) and commands its head at the deadline; its restored copy has the same settings and token."""
    cams = ucr3_cameras()
    setup = ControlSetup({0: cams[0]}, {0: LIMITS}, {0: WIDE}, ValueParams(), SearchParams(), TurnConfig())
    node = TrackerNode(0, cams[0], 1, TrackerConfig(), setup)
    x = np.array([[6.0, 6.0, 0.0, 0.0]])
    uv = cams[0].project(WIDE, x).uv_px
    node.handle(TrackWeights(0.0, {}, 2.0))
    out = node.handle(TargetDetections(0.0, 0.0, WIDE, uv))
    assert node.cycle is None and len(node.tracks) == 1 and node.counters["turns"] >= 1
    assert not any(isinstance(o, HeadCommand) for o in out)
    cmds = [o for o in node.handle(Tick(0.6)) if isinstance(o, HeadCommand)]
    assert len(cmds) == 1 and cmds[0].for_capture_s == 1.0
    assert cmds[0].zoom > WIDE.zoom  # one target in the middle of the room: the lone camera zooms in on it
    st = node.status()
    assert st.setting == [cmds[0].pan_rad, cmds[0].tilt_rad, cmds[0].zoom] and st.token["sender"] == 0
    back = TrackerNode.restore(node.snapshot(), cams[0], setup)
    assert back.snapshot() == node.snapshot()
    assert back.weights.default == 2.0 and back.turns.settings == node.turns.settings


def test_a_turn_token_for_a_node_without_control_is_counted_not_taken():
    cams = ucr3_cameras()
    node = TrackerNode(1, cams[1], 3)
    msg = TurnMsg(0, 1, 0, 1, 1, 1.0, (TurnEntry(0, 0.0, -0.5, 700.0, True),))
    node.handle(NeighbourUp(0.0, 0))
    assert node.handle(MessageReceived(0.0, 0, wire.encode(msg))) == []
    assert node.counters["unexpected_messages"] == 1
    node.handle(NeighbourDown(1.0, 0))


def test_bad_control_setups_and_turn_parameters_are_refused():
    cams = ucr3_cameras()
    with pytest.raises(ConfigError, match="same cameras"):
        ControlSetup({0: cams[0], 1: cams[1]}, {0: LIMITS}, {0: WIDE, 1: WIDE})
    with pytest.raises(ConfigError, match="lost_s"):
        TurnConfig(resend_s=1.0, lost_s=0.5)
    with pytest.raises(ConfigError, match="no camera 5"):
        Turns(5, _setup(), np.random.default_rng(0))


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=120))
def test_turn_messages_round_trip_and_random_bodies_raise_only_wire_error(body):
    m = TurnMsg(3, 70000, 12, 4, 1, 2.5, tuple(TurnEntry(i, 0.25 * i, -0.5, 800.0 + i, i % 2 == 0)
                                                    for i in range(3)))
    back = wire.decode(wire.encode(m))
    assert back == m
    with contextlib.suppress(WireError):
        wire.decode(bytes((wire.WIRE_VERSION, TurnMsg.TYPE_ID)) + body)
