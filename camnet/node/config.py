"""Parameters of the online calibration node, in sections, with per-approach defaults.

`NodeConfig` is what a node is built with; each section is one part's parameters (docs/node_parameters.md is
generated from this module: `python -m camnet.node.parameter_table --write docs/node_parameters.md`, and a test
fails when it is stale). Every field's `doc` says what it does and why its default; a default that differs between the
approaches is given by `_APPROACH_DEFAULTS`.

Keys are addressed by dotted paths (`factors.epoch_s`), in the daemon's TOML as tables (`[calibration.factors]`)
and on the simulator's command line as `--node-param factors.epoch_s=60`.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field

from camnet.errors import ConfigError

APPROACHES = ("p2p", "cluster")


def _doc(text: str, **kw):
    return field(metadata={"doc": text}, **kw)


@dataclass(frozen=True)
class PairsConfig:
    """Edge estimation: each pair edge's bounded correspondence set, its evicted-frame prior, two-view fits."""

    min_frames: int = _doc("frames a pair needs before its first two-view fit; from fewer (or from one short "
                           "stretch of waving) the two-view problem often has a confident fit in a wrong basin",
                           default=40)
    min_cells: int = _doc("distinct image/depth cells those frames must cover before a first fit", default=8)
    capacity: int = _doc("frames kept per edge; frames evicted from a full set live on as the edge's 6x6 prior "
                         "(their Gauss-Newton information), so memory is bounded and no data is lost", default=150)
    min_wand_px: float = _doc("a frame whose wand is shorter than this (px) in either image stays out of the "
                              "sets: a wand a few pixels long fixes its depth so poorly that the two-view fit is "
                              "biased and over-confident (0: no limit)", default=0.0)
    reestimate_fraction: float = _doc("once full, a set is re-estimated when the frames seen since the last fit "
                                      "reach this fraction of all frames seen (geometric: ~10 fits per edge)",
                                      default=1.0)
    reestimate_min_new: int = _doc("... and at least this many new frames", default=10)

    def validate(self) -> None:
        _check(self.min_frames >= 4, "pairs.min_frames must be ≥ 4 (8 points)", self.min_frames)
        _check(self.min_cells >= 1, "pairs.min_cells must be ≥ 1", self.min_cells)
        _check(self.capacity >= self.min_frames, f"pairs.capacity must be ≥ pairs.min_frames ({self.min_frames})",
               self.capacity)
        _check(self.min_wand_px >= 0, "pairs.min_wand_px must be ≥ 0", self.min_wand_px)
        _check(self.reestimate_fraction > 0, "pairs.reestimate_fraction must be > 0", self.reestimate_fraction)
        _check(self.reestimate_min_new >= 1, "pairs.reestimate_min_new must be ≥ 1", self.reestimate_min_new)


@dataclass(frozen=True)
class FramesConfig:
    """Multi-view frames: a node's own and its neighbours' sightings of one capture, the neighbourhood bundle
    adjustment of the edges it owns, and resection of a pose no edge gives."""

    capacity: int = _doc("multi-view frames kept (well spread over the own image and the depth range; a full set "
                         "gives up the frames another node counts in the factor solve first)",
                         default=1000)
    min_frames: int = _doc("frames shared with neighbours before a neighbourhood adjustment or a resection; an "
                           "edge of the adjustment needs as many frames with that neighbour", default=30)
    adjust_interval_s: float = _doc("at most one neighbourhood adjustment per this interval (about 0.7 s of CPU "
                                    "each on cube50)", default=45.0)
    resection_interval_s: float = _doc("at most one resection (or refinement of a resected pose) per this "
                                       "interval", default=4.0)
    member_edges: bool = _doc("cluster: a head's neighbourhood adjustment also estimates the edges between its "
                              "members (which do not hear each other) and unicasts them to both", default=True)

    def validate(self) -> None:
        _check(self.min_frames >= 5, "frames.min_frames must be ≥ 5", self.min_frames)
        _check(self.capacity >= self.min_frames, f"frames.capacity must be ≥ frames.min_frames ({self.min_frames})",
               self.capacity)
        _check(self.adjust_interval_s > 0, "frames.adjust_interval_s must be > 0", self.adjust_interval_s)
        _check(self.resection_interval_s > 0, "frames.resection_interval_s must be > 0", self.resection_interval_s)


@dataclass(frozen=True)
class FactorsConfig:
    """The factor solve: the network's bundle adjustment split into one factor per node (its owned multi-view
    frames, the wand eliminated), solved in epochs of Chebyshev iteration, each an inexact Gauss-Newton step."""

    enabled: bool = _doc("the factor solve runs (otherwise the pose graph of edges gives every pose)",
                         default=True)
    epoch_s: float = _doc("one epoch on the shared clock: factors relinearised at its start, poses moved at its "
                          "end. Shorter epochs move the poses towards the optimum sooner but cost bits: at 30 s the "
                          "cluster's bits stay within 1.4-1.5x its pose graph's on cube50 (its heads' unicasts "
                          "reach members that hear little else)", default=30.0)
    cheb_iterations: int = _doc("iterations in an epoch (one 6-vector each way between a factor and a pose per "
                                "iteration)", default=20)
    min_frames: int = _doc("owned frames a node needs for a factor (low on purpose: a camera that is rarely the "
                           "best observer still owns a few frames, and their other sightings count only there)",
                           default=5)
    census_interval_s: float = _doc("p2p: how often a node announces its frames' view counts, which decide who "
                                    "owns a frame", default=5.0)
    lambda_min: float = _doc("the bottom of the interval assumed to hold the spectrum of the block-Jacobi "
                             "preconditioned system (cube50: 0.0014-2.35 with the free gauge); set high, it only "
                             "slows the slowest modes", default=0.003)
    lambda_max: float = _doc("its top; above the true top the iteration diverges, hence the margin", default=4.0)
    max_missing: float = _doc("an epoch's step is not taken if the pose missed more than this share of its "
                              "factors' gradients in it (a missed one counts as it was an iteration before; "
                              "Chebyshev's recurrence amplifies the inconsistency: tiny8 with 20 % loss ends "
                              "0.28 m off at 0.1)", default=0.05)
    step_max_m: float = _doc("an epoch's step that would move a camera further than this is shortened to it (a "
                             "trust region: a step from a linearisation far from the optimum is the least "
                             "reliable)", default=0.3)
    step_max_deg: float = _doc("... or turn it by more than this", default=2.0)
    min_headroom: float = _doc("below this fraction of its radio budget left, a node leaves the factor solve and "
                               "its pose comes from the pose graph until the budget is back above 1.5x it",
                               default=0.5)

    @property
    def cheb_interval_s(self) -> float:
        return self.epoch_s / self.cheb_iterations

    def validate(self) -> None:
        _check(self.epoch_s > 0, "factors.epoch_s must be > 0", self.epoch_s)
        _check(2 <= self.cheb_iterations <= 128,
               "factors.cheb_iterations must be in 2..128 (an iteration travels in 7 bits)", self.cheb_iterations)
        _check(self.min_frames >= 1, "factors.min_frames must be ≥ 1", self.min_frames)
        _check(self.census_interval_s > 0, "factors.census_interval_s must be > 0", self.census_interval_s)
        _check(0 < self.lambda_min < self.lambda_max, "factors.lambda_min must be in (0, factors.lambda_max)",
               self.lambda_min)
        _check(0 <= self.max_missing < 1, "factors.max_missing must be in [0, 1)", self.max_missing)
        _check(self.step_max_m > 0 and self.step_max_deg > 0, "factors.step_max_m and step_max_deg must be > 0",
               (self.step_max_m, self.step_max_deg))
        _check(0 <= self.min_headroom < 1, "factors.min_headroom must be in [0, 1)", self.min_headroom)


@dataclass(frozen=True)
class BroadcastConfig:
    """When estimates go out: on a change of κσ, at most every min_interval, at least every heartbeat."""

    edge_kappa: float = _doc("an edge estimate is sent when it moved by more than this many σ or its covariance "
                             "trace shrank 4x", default=1.0)
    global_kappa: float = _doc("a pose is sent when it moved by more than this many σ of what its inputs resolve "
                               "or its covariance trace halved, and at once when its reference changes",
                               default=0.5)
    min_interval_s: float = _doc("at most one message per edge and per pose per this interval", default=4.0)
    heartbeat_s: float = _doc("at least one per this interval, which repairs lost messages", default=15.0)

    def validate(self) -> None:
        _check(self.edge_kappa > 0 and self.global_kappa > 0, "broadcast.edge_kappa and global_kappa must be > 0",
               (self.edge_kappa, self.global_kappa))
        _check(self.min_interval_s >= 0, "broadcast.min_interval_s must be ≥ 0", self.min_interval_s)
        _check(self.heartbeat_s > 0, "broadcast.heartbeat_s must be > 0", self.heartbeat_s)


@dataclass(frozen=True)
class MovedConfig:
    """p2p: the watch for a moved (bumped) camera (camnet/node/moved.py): each multi-view frame's wand, triangulated
    from the own sighting and one posed neighbour's with the poses held, scored per neighbour by a one-sided CUSUM of
    its normalised squared residual; the camera moved when most of its neighbours' CUSUMs alarm."""

    enabled: bool = _doc("p2p: the node watches its residuals against its neighbours' view of the wand, and on "
                         "detecting that its camera moved drops its own evidence and calibrates again", default=True)
    init_frames: int = _doc("frames a neighbour's residual baseline is learnt from before its CUSUM runs",
                            default=30)
    min_sigma_px: float = _doc("the baseline's floor (RMS px per frame and neighbour): a residual must exceed "
                               "about 2x this, frame after frame, to count (the held poses are not exact, and a "
                               "moved camera's residual is several px: 2 degrees at f = 330 px is 11 px)",
                               default=1.0)
    drift: float = _doc("the CUSUM's allowance per frame, in units of the baseline's mean square: frames with a "
                        "normalised squared residual below it pull the sum down", default=4.0)
    clip: float = _doc("one frame adds at most this (normalised squared residual), so a mismatched LED or two "
                       "cannot raise an alarm alone", default=25.0)
    threshold: float = _doc("the CUSUM's alarm level: with clip 25 and drift 4, three frames far off in a row",
                            default=60.0)
    pose_gate_chi2: float = _doc("a neighbour's watch starts again (baseline and CUSUM) when the own held pose or "
                                 "the neighbour's leaves the one its baseline is of by more than this squared "
                                 "Mahalanobis distance under the pose's covariance (6: a χ²₆'s mean, about one σ): "
                                 "the residual then measures the poses' change, not the camera's. Narrow, because "
                                 "a false alarm throws a camera's calibration away: at 22.46 cube50 seed 1 raised "
                                 "one in 300 s; at 6 a pure roll of ring6 seed 2 goes undetected", default=6.0)
    window_s: float = _doc("a neighbour's alarm counts towards the own camera's move for this long (capture time)",
                           default=20.0)

    def validate(self) -> None:
        _check(self.init_frames >= 5, "moved.init_frames must be ≥ 5", self.init_frames)
        _check(self.min_sigma_px > 0, "moved.min_sigma_px must be > 0", self.min_sigma_px)
        _check(self.drift > 1, "moved.drift must be > 1 (the baseline's mean)", self.drift)
        _check(self.clip > self.drift, "moved.clip must be > moved.drift", self.clip)
        _check(self.threshold > 0, "moved.threshold must be > 0", self.threshold)
        _check(self.window_s > 0, "moved.window_s must be > 0", self.window_s)
        _check(self.pose_gate_chi2 > 0, "moved.pose_gate_chi2 must be > 0", self.pose_gate_chi2)


SECTIONS: dict[str, type] = {"pairs": PairsConfig, "frames": FramesConfig, "factors": FactorsConfig,
                             "broadcast": BroadcastConfig, "moved": MovedConfig}

# what differs between the approaches, by dotted key
_APPROACH_DEFAULTS: dict[str, dict[str, object]] = {
    "p2p": {},
    "cluster": {},
}


@dataclass(frozen=True)
class NodeConfig:
    approach: str = _doc("p2p: every camera broadcasts its sightings and estimates the edges to higher ids; "
                         "cluster: cameras that see the wand form single-hop clusters whose head collects its "
                         "members' sightings (members' receivers off)", default="p2p")
    wand_length_m: float = _doc("distance between the wand's two LEDs", default=1.0)
    sigma_px: float | None = _doc("pixel noise; unset: estimated from each fit's residuals", default=None)
    match_window_s: float = _doc("how long a sighting waits for the neighbours' sightings of the same capture",
                                 default=1.0)
    pairs: PairsConfig = field(default_factory=PairsConfig)
    frames: FramesConfig = field(default_factory=FramesConfig)
    factors: FactorsConfig | None = None  # None: the approach's defaults
    broadcast: BroadcastConfig = field(default_factory=BroadcastConfig)
    moved: MovedConfig = field(default_factory=MovedConfig)

    def __post_init__(self) -> None:
        if self.approach not in APPROACHES:
            raise ConfigError(f"approach must be one of {', '.join(APPROACHES)}, found {self.approach!r}")
        if self.factors is None:
            object.__setattr__(self, "factors", FactorsConfig(**_section_defaults(self.approach, "factors")))
        _check(self.wand_length_m > 0, "wand_length_m must be > 0", self.wand_length_m)
        _check(self.sigma_px is None or self.sigma_px > 0, "sigma_px must be > 0 (or unset)", self.sigma_px)
        _check(self.match_window_s > 0, "match_window_s must be > 0", self.match_window_s)
        for name in SECTIONS:
            getattr(self, name).validate()

    # -- building from user input -----------------------------------------------------------------------
    @classmethod
    def build(cls, approach: str = "p2p", **values) -> NodeConfig:
        """A config from dotted keys or nested section tables (`{"factors.epoch_s": 60}` or
        `{"factors": {"epoch_s": 60}}`), each checked by name and type; what is not given takes the
        approach's default."""
        if approach not in APPROACHES:
            raise ConfigError(f"approach must be one of {', '.join(APPROACHES)}, found {approach!r}")
        flat = dict(_flatten(values))
        top: dict[str, object] = {}
        sections: dict[str, dict[str, object]] = {s: _section_defaults(approach, s) for s in SECTIONS}
        for key, v in flat.items():
            sec, _, name = key.rpartition(".")
            if sec:
                if sec not in SECTIONS or name not in _field_types(SECTIONS[sec]):
                    raise ConfigError(f"unknown node parameter {key!r}; {_known()}")
                sections[sec][name] = _typed(key, v, _field_types(SECTIONS[sec])[name])
            else:
                if name in SECTIONS or name == "approach" or name not in _field_types(cls):
                    raise ConfigError(f"unknown node parameter {key!r}; {_known()}")
                top[name] = _typed(key, v, _field_types(cls)[name])
        return cls(approach=approach, **top, **{s: SECTIONS[s](**kw) for s, kw in sections.items()})

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> NodeConfig:
        if not isinstance(d, dict):
            raise ConfigError(f"a node config is a table of parameters, found {d!r}")
        d = dict(d)
        return cls.build(d.pop("approach", "p2p"), **d)

    def overrides(self) -> dict[str, object]:
        """The dotted keys whose value differs from the approach's default."""
        base = _flatten(NodeConfig.build(self.approach).to_dict())
        return {k: v for k, v in _flatten(self.to_dict()) if dict(base).get(k) != v}


def _section_defaults(approach: str, section: str) -> dict[str, object]:
    return {k.split(".", 1)[1]: v for k, v in _APPROACH_DEFAULTS[approach].items() if k.startswith(section + ".")}


def _flatten(d: dict, prefix: str = "") -> list[tuple[str, object]]:
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _flatten(v, key + ".")
        else:
            out.append((key, v))
    return out


@typing.no_type_check
def _field_types(cls: type) -> dict[str, object]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _typed(key: str, v, tp):
    allowed = typing.get_args(tp) if typing.get_origin(tp) is not None else (tp,)
    if v is None and type(None) in allowed:
        return None
    if float in allowed and isinstance(v, int) and not isinstance(v, bool):
        if abs(v) >= 2**1023:
            raise ConfigError(f"node parameter {key!r} must be a finite number, found an integer beyond the "
                              "float range (1.8e308)")
        v = float(v)
    if not any(isinstance(v, a) and not (isinstance(v, bool) and a is not bool) for a in allowed
               if isinstance(a, type)):
        names = " or ".join(a.__name__ for a in allowed if a is not type(None))
        raise ConfigError(f"node parameter {key!r} must be {names}, found {v!r}")
    if isinstance(v, float) and not math.isfinite(v):
        raise ConfigError(f"node parameter {key!r} must be finite, found {v!r}")
    return v


def _check(ok: bool, text: str, found) -> None:
    if not ok:
        raise ConfigError(f"{text}, found {found}")


def _known() -> str:
    keys = [f.name for f in dataclasses.fields(NodeConfig) if f.name not in SECTIONS and f.name != "approach"]
    keys += [f"{s}.{f.name}" for s, c in SECTIONS.items() for f in dataclasses.fields(c)]
    return "known: " + ", ".join(keys) + " (docs/node_parameters.md)"
