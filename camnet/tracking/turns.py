"""The cameras' turns at choosing the next settings, run between the tracker brains over the network (papers/002,
Sec. V; docs/tracking.md, "Turns over the network").

One token travels between the cameras: `TurnMsg`, numbered by ``seq`` over the whole run. It carries every
camera's setting for the next image as its holder knows them, which cameras found nothing to change in their last
turn of this image, and the camera whose turn is next. The holder, once its tracker has the posteriors of image k
and before that image's deadline (``plan_s`` after its capture, the paper's t_ε), maximises V over its own setting
with the others held (control.best_response, from its own tracks' priors at image k + 1) and passes the token to
the camera the ordering draws (the biased one of Eqs. 20-24 unless the body gives another). A token that arrives
before its holder's posteriors waits for them; one that arrives after the deadline waits for the next image, so it
never stops travelling for long.

An image's turns end at its deadline, after ``max_turns``, or when every present camera has found nothing to
change (the optimum). With the body's clock (``clock``) a turn's search itself ends by the deadline
(control.TimeBudget: a piece of the search starts only if it is expected to end in time) and keeps the best
setting it found; without one a turn takes no time. At the deadline every camera commands its head
(`HeadCommand`) to its own setting in the newest token it heard, and the head moves for the rest of the period.

Loss. The sender repeats its token every ``resend_s`` until it hears a newer one (the next holder's token is the
acknowledgement), but only while the holder can take a turn with it: while the sender's own image's turns are open
(from its posteriors to the deadline, the repeat clock starting at their opening) and, for a token of that image,
not over (``max_turns`` taken, or every present camera settled). Other repeats would reach nobody who can act.
When the token has not moved for ``lost_s`` (longer than an image period: its named holder is gone or has no
images to plan from), the lowest-id present camera other than that holder takes it up. Two tokens (a slow one and
a taken-up one) meet at some node: the larger ``seq`` wins, then the lower sender.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from camnet import wire
from camnet.brain import Broadcast, HeadCommand, Output
from camnet.errors import ConfigError
from camnet.tracking.control import Ordering, PtzLimits, SearchParams, TimeBudget, best_response, biased_order
from camnet.tracking.messages import TurnEntry, TurnMsg
from camnet.tracking.value import Target, ValueModel, ValueParams
from camnet.tracking.views import PtzSetting, TargetCamera

TURNS = "t"


@dataclass(frozen=True)
class TurnConfig:
    """When the turns run (docs/tracking.md, "Turns over the network")."""

    plan_s: float = 0.5  # the turns end this long after the image; the heads move for the rest of the period
    max_turns: int = 9  # turns per image at most (three per camera of the paper's room)
    resend_s: float = 0.2  # the token is repeated until a newer one is heard
    lost_s: float = 3.0  # no token heard for this long: the lowest present id takes it up

    def __post_init__(self) -> None:
        bad = [k for k, ok in (("plan_s", self.plan_s > 0), ("max_turns", self.max_turns >= 1),
                               ("resend_s", self.resend_s > 0), ("lost_s", self.lost_s > self.resend_s)) if not ok]
        if bad:
            raise ConfigError(f"turn parameter out of range: {bad[0]} = {getattr(self, bad[0])}",
                              where=f"turns.{bad[0]}")


@dataclass
class ControlSetup:
    """What every tracking node knows of every camera that chooses its settings: its model, its head's reach and
    its setting before the first turn (by node id), and how the value is computed and searched."""

    cameras: dict[int, TargetCamera]
    limits: dict[int, PtzLimits]
    start: dict[int, PtzSetting]
    value: ValueParams = field(default_factory=ValueParams)
    search: SearchParams = field(default_factory=SearchParams)
    turns: TurnConfig = field(default_factory=TurnConfig)

    def __post_init__(self) -> None:
        if not self.cameras or set(self.limits) != set(self.cameras) or set(self.start) != set(self.cameras):
            raise ConfigError("the control setup needs a model, limits and a start setting for the same cameras "
                              f"(models {sorted(self.cameras)}, limits {sorted(self.limits)}, "
                              f"starts {sorted(self.start)})")
        if len(self.cameras) > TurnMsg.MAX_CAMERAS:
            raise ConfigError(f"at most {TurnMsg.MAX_CAMERAS} cameras take turns, found {len(self.cameras)}")


@dataclass
class _Plan:
    """The image whose posteriors this node plans the next settings from."""

    cycle: int
    targets: list[Target]
    deadline_s: float
    for_capture_s: float
    commanded: bool = False


class Turns:
    """The tracker brain's part that takes its camera's turns. The tracker calls `plan` after each image's last
    consensus round, `on_token` with every `TurnMsg`, and `tick` on its timer; each returns the outputs.
    ``clock``: the body's clock on its events' time scale, read only to end a turn by the image's deadline."""

    def __init__(self, node_id: int, setup: ControlSetup, rng: np.random.Generator,
                 order: Ordering = biased_order, counters: dict[str, int] | None = None,
                 clock: Callable[[], float] | None = None) -> None:
        if node_id not in setup.cameras:
            raise ConfigError(f"node {node_id} takes turns but the control setup has no camera {node_id} "
                              f"(it has {sorted(setup.cameras)})")
        self.node_id = node_id
        self.setup = setup
        self.rng = rng
        self.order = order
        self.clock = clock
        self.search_spent: dict[str, float] = {}  # this processor's slowest time per setting evaluated
        self.counters = {} if counters is None else counters
        self.settings: dict[int, PtzSetting] = {i: setup.limits[i].clip(s) for i, s in setup.start.items()}
        self.settled: set[int] = set()
        self.token = TurnMsg(min(setup.cameras), 0, 0, 0, min(setup.cameras), 0.0, ())  # nobody's yet: seq 0
        self.t_token_s: float | None = None  # when the newest token was heard or sent
        self.t_resent_s = 0.0
        self.plan_: _Plan | None = None

    # --- events -------------------------------------------------------------------------------------
    def plan(self, t_s: float, cycle: int, t_capture_s: float, period_s: float, targets: list[Target],
             present: set[int]) -> list[Output]:
        """The posteriors of image ``cycle`` are in: ``targets`` are the tracks' priors at the next image."""
        out = self._command(t_s, force=True)  # a previous image's command not yet out (no tick since its deadline)
        self.plan_ = _Plan(cycle, targets, t_capture_s + self.setup.turns.plan_s, t_capture_s + period_s)
        self.t_resent_s = max(self.t_resent_s, t_s)  # the holder plans now too: give it a repeat interval to answer
        if self.t_token_s is None:
            self.t_token_s = t_s
        return out + self._maybe_turn(t_s, present)

    def on_token(self, msg: TurnMsg, t_s: float, present: set[int]) -> list[Output]:
        if (msg.seq, -msg.sender) <= (self.token.seq, -self.token.sender):
            self._count("turn_tokens_stale")
            return []
        self._take_token(msg, t_s)
        return self._maybe_turn(t_s, present)

    def tick(self, t_s: float, present: set[int]) -> list[Output]:
        out = self._command(t_s)
        if self.t_token_s is None:
            return out
        t = self.token
        if (t.sender == self.node_id and t.next != self.node_id and t.seq > 0 and self._holder_can_turn(t_s, present)
                and t_s - self.t_resent_s >= self.setup.turns.resend_s):
            self.t_resent_s = t_s
            self._count("turn_tokens_resent")
            out.append(self._broadcast(self.token))
        if t_s - self.t_token_s >= self.setup.turns.lost_s:
            # the named holder is gone or cannot plan: the lowest other present camera takes the token up
            others = (({self.node_id} | present) & set(self.setup.cameras)) - {self.token.next}
            if others and self.node_id == min(others):
                self._count("turn_tokens_taken_up")
                self.token = TurnMsg(self.node_id, self.token.seq, self.token.cycle, self.token.turn,
                                     self.node_id, self.token.value, self.token.entries)
                self.t_token_s = t_s
                out += self._maybe_turn(t_s, present)
        return out

    def _holder_can_turn(self, t_s: float, present: set[int]) -> bool:
        """The token's holder could take a turn with it now, as far as this node knows: this node's image's turns
        are open, and the token is of an earlier image (its holder starts this one) or of this image with its
        turns not over."""
        p, t = self.plan_, self.token
        if p is None or t_s >= p.deadline_s:
            return False
        alive = ({self.node_id} | present) & set(self.setup.cameras)
        return t.cycle < p.cycle or (t.turn < self.setup.turns.max_turns and not alive <= self.settled)

    def _command(self, t_s: float, force: bool = False) -> list[Output]:
        """The head's command for the planned image, once its deadline has passed (or now, with ``force``)."""
        p = self.plan_
        if p is None or p.commanded or not (force or t_s >= p.deadline_s):
            return []
        p.commanded = True
        s = self.settings[self.node_id]
        return [HeadCommand(s.pan_rad, s.tilt_rad, s.zoom, p.for_capture_s)]

    # --- the token ------------------------------------------------------------------------------------
    def _take_token(self, msg: TurnMsg, t_s: float) -> None:
        for e in msg.entries:
            if e.camera in self.settings:
                self.settings[e.camera] = self.setup.limits[e.camera].clip(PtzSetting(e.pan_rad, e.tilt_rad, e.zoom))
        self.settled = {e.camera for e in msg.entries if e.settled}
        self.token = msg
        self.t_token_s = t_s
        self._count("turn_tokens_heard")

    def _maybe_turn(self, t_s: float, present: set[int]) -> list[Output]:
        """Take the turns this node holds the token for while its image's turns are open."""
        out: list[Output] = []
        while self.token.next == self.node_id:
            p = self.plan_
            now_s = t_s if self.clock is None else self.clock()  # a turn just taken has taken time
            # a turn's setting up and its draw of the next holder, at the slowest they have taken, must fit too
            spare_s = self.search_spent.get("before_search", 0.0) + self.search_spent.get("after_search", 0.0)
            if p is None or now_s + spare_s >= p.deadline_s or p.cycle < self.token.cycle:
                return out  # the posteriors of an image not yet in, or its deadline passed: the token waits
            alive = sorted(({self.node_id} | present) & set(self.setup.cameras))
            turn, settled = self.token.turn, set(self.settled)
            if p.cycle > self.token.cycle:  # the first turn of a new image
                turn, settled = 0, set()
            if turn >= self.setup.turns.max_turns or set(alive) <= settled:
                return out  # this image's turns are over; the token waits for the next one
            nxt, value, moved = self._turn(p, alive)
            settled = {self.node_id} if moved else settled | {self.node_id}
            self.token = TurnMsg(self.node_id, self.token.seq + 1, p.cycle, turn + 1, nxt, value,
                                 tuple(TurnEntry(i, s.pan_rad, s.tilt_rad, s.zoom, i in settled)
                                       for i, s in sorted(self.settings.items())))
            self.settled = settled
            self.t_token_s = self.t_resent_s = t_s
            self._count("turns")
            out.append(self._broadcast(self.token))
        return out

    def _turn(self, p: _Plan, alive: list[int]) -> tuple[int, float, bool]:
        """This camera's best response with the present cameras' settings held; the next holder."""
        timer = TimeBudget(self.clock, p.deadline_s, self.search_spent)
        cams = [self.setup.cameras[i] for i in alive]
        model = ValueModel(cams, p.targets, self.setup.value)
        settings = [self.settings[i] for i in alive]
        terms = timer.run("before_search", lambda: [model.term(j, s) for j, s in enumerate(settings)], check=False)
        me = alive.index(self.node_id)
        if p.targets:
            # the search ends early enough for what follows it in the turn (the draw of the next holder)
            r = best_response(model, me, settings, terms, self.setup.limits[self.node_id], self.setup.search,
                              TimeBudget(self.clock, p.deadline_s - timer.per_setting_s("after_search"),
                                         self.search_spent))
            self.settings[self.node_id] = settings[me] = r.setting
            terms[me], value, moved = r.term, r.value, r.moved
            if r.cut:
                self._count("turns_cut_at_deadline")
        else:
            value, moved = 0.0, False  # nothing to plan for: the setting stays
        nxt = self.node_id
        if len(alive) > 1:
            nxt = alive[timer.run("after_search", lambda: self.order(model, terms, settings, me, self.rng),
                                  check=False)]
        return nxt, float(value), moved

    def _broadcast(self, msg: TurnMsg) -> Broadcast:
        return Broadcast(wire.encode(msg), "turn", TURNS)

    def _count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    # --- state ----------------------------------------------------------------------------------------
    def to_json(self) -> dict:
        t = self.token
        return {"settings": {str(i): [s.pan_rad, s.tilt_rad, s.zoom] for i, s in self.settings.items()},
                "token": {"sender": t.sender, "seq": t.seq, "cycle": t.cycle, "turn": t.turn, "next": t.next,
                          "value": t.value, "settled": sorted(self.settled)}}

    def restore(self, d: dict) -> None:
        for i, v in d["settings"].items():
            if int(i) in self.settings:
                self.settings[int(i)] = PtzSetting(*map(float, v))
        t = d["token"]
        self.settled = {int(i) for i in t["settled"]}
        self.token = TurnMsg(int(t["sender"]), int(t["seq"]), int(t["cycle"]), int(t["turn"]), int(t["next"]),
                             float(t["value"]),
                             tuple(TurnEntry(i, s.pan_rad, s.tilt_rad, s.zoom, i in self.settled)
                                   for i, s in sorted(self.settings.items())))
