"""Node parameters (docs/p2p.md explains each and the choice of default)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from camnet.errors import ConfigError

APPROACHES = ("p2p", "faithful", "centralized", "offline", "cluster", "cluster-faithful")


@dataclass(frozen=True)
class NodeConfig:
    approach: str = "p2p"
    wand_length_m: float = 1.0
    sigma_px: float | None = None  # pixel noise; None: estimated from each fit's residuals
    match_window_s: float = 1.0  # how long a measurement waits for its partner from a neighbour
    # p2p: per-edge bounded, well-spread correspondence set, re-estimated whole (warm start)
    min_frames: int = (
        40  # the paper's floor is 8 correspondences; fewer than ~40 frames often fit a wrong basin
    )
    min_cells: int = 8  # distinct image/depth cells the frames must cover before a first estimate
    pair_capacity: int = 150  # frames kept per edge; evicted frames live on as the edge's 6x6 prior
    # a frame whose wand is shorter than this in either image stays out of the pair sets: a wand a few pixels long
    # fixes its depth so poorly that the two-view fit is biased and over-confident (docs/p2p.md, "at scale")
    min_wand_px: float = 0.0
    reestimate_fraction: float = 1.0  # re-estimate the set once new frames ≥ this × frames seen so far ...
    reestimate_min_new: int = 10  # ... and at least this many
    # p2p/cluster: multi-view frames (own + every neighbour's measurement of a capture, local_ba.py) serve
    # `resection`: a node without a usable pair edge takes its pose from posed neighbours (PnP + adjustment);
    # `local_ba`: every node's pose from the adjustment with its neighbours fixed (block-coordinate descent on the
    # network's bundle adjustment; off: measured to stall or diverge on cube50, docs/p2p.md)
    resection: bool = True
    local_ba: bool = False
    # `nbhd_ba`: the owner's edges from a bundle adjustment of its whole radio neighbourhood on those frames (the
    # own camera the gauge), instead of two-view estimates: the wand triangulated from every camera that saw it
    nbhd_ba: bool = True
    nbhd_interval_s: float = 45.0  # at most one neighbourhood adjustment per this interval (≈0.7 s CPU each)
    local_capacity: int = 1000  # multi-view frames kept (own + every neighbour's measurement of the capture)
    cluster_local_capacity: int = 1000  # the same for a cluster head (own + members'; 150 until session 5)
    # cluster: a head's neighbourhood adjustment also estimates the edges between its members (which do not hear
    # each other) and unicasts them to both; each head's frames are its own, so the parts of an edge add up
    member_edges: bool = True
    local_min_frames: int = 30  # frames shared with posed neighbours before the adjustment replaces the pose graph
    local_ba_interval_s: float = 4.0  # at most one adjustment per this interval
    # `gbp` (p2p, off): Gaussian belief propagation on the network's bundle adjustment, split into one factor per node
    # (its owned multi-view frames, structure eliminated); a node's pose is its belief once it has one
    gbp: bool = False
    gbp_interval_s: float = 5.0  # one round of messages (factors, then poses half a round later), on the clock
    gbp_epoch_rounds: int = 6  # rounds per epoch: factors relinearised at its start, poses moved at its end
    # messages are carried from one epoch into the next (first order), in cycles of this many epochs on the shared
    # clock, each cycle starting from empty messages (1: every epoch from empty). Carried for good, they hold the
    # poses (cube50: 25-49 mm); restarted every epoch, the network-wide modes never build up (docs/p2p.md)
    gbp_keep_epochs: int = 3
    gbp_min_frames: int = 5  # owned frames a node needs for a factor (a camera's few frames still count)
    census_interval_s: float = 5.0  # how often a node announces its frames' view counts (FrameCensusMsg)
    # the same in the cluster approach, on by default: each head's collected frames are one factor over it and
    # its members (docs/cluster_calibration.md); rounds twice as long keep its bits received within budget
    cluster_gbp: bool = True
    cluster_gbp_interval_s: float = 10.0
    # how the factors are solved (p2p; cluster_gbp_solver in the cluster approach): "bp", belief propagation in
    # epochs (above); "chebyshev", each epoch one Gauss–Newton step whose linear system is solved by
    # `cheb_iterations` Chebyshev iterations preconditioned by each pose's own block of the factors (one 6-vector
    # each way between a factor and a pose per iteration; its fixed point is the factors' optimum, but the
    # network-wide modes converge slowly); "alternate", the two in turn, epoch by epoch on the shared clock, the
    # pose published after each Chebyshev epoch (docs/p2p.md, "The Chebyshev solve"). "alternate" needs both
    # epochs equally long
    gbp_solver: str = "bp"
    cluster_gbp_solver: str = "alternate"
    cheb_interval_s: float = 3.0  # one iteration: factors' gradients at its start, poses' trial points half later
    cheb_iterations: int = 20  # iterations per epoch (factors relinearised at its start, poses moved at its end)
    # the interval assumed to hold the spectrum of the preconditioned system (cube50: 0.0005–2.35). Above it the
    # iteration diverges, so the top has a margin; a bottom set high only slows the slowest modes
    cheb_lambda_min: float = 0.003
    cheb_lambda_max: float = 4.0
    # a Chebyshev step at an epoch's end is not taken if the pose missed more than this share of its factors'
    # gradients (lost messages leave the residuals stale), or if it moves the camera further than this
    cheb_max_missing: float = 0.05
    # the gauge of the Chebyshev solve: "free", every pose iterates, the reference's too, and at the epoch's end
    # the network takes away the rigid motion that moves the reference (the reference's step, relayed over the
    # solve's links, GaugeMsg); "anchored", the reference is held fixed through the iteration. Anchored, the
    # network turning about the reference is the slowest mode (cube50: D⁻¹H's eigenvalue 0.0005 against 0.0014
    # for the slowest with a free gauge), docs/p2p.md
    cheb_gauge: str = "free"
    gbp_step_max_m: float = 0.3
    gbp_step_max_deg: float = 2.0
    # broadcasts of estimates: on a change of κ σ, at most every min_interval, at least every heartbeat
    edge_kappa: float = 1.0
    global_kappa: float = 0.5
    min_interval_s: float = 4.0
    heartbeat_s: float = 15.0
    # faithful: |C^{i,k}| > faithful_batch - 1 triggers a local calibration on the unused correspondences
    faithful_batch: int = 9
    # centralized
    sink: int = 0
    solve_interval_s: float = 60.0
    beacon_interval_s: float = 30.0
    forward_buffer: int = 2000  # measurements a node holds while it has no route

    def __post_init__(self) -> None:
        if self.approach not in APPROACHES:
            raise ConfigError(f"approach must be one of {', '.join(APPROACHES)}, found {self.approach!r}")
        if not self.wand_length_m > 0:
            raise ConfigError(f"wand_length_m must be > 0, found {self.wand_length_m}")
        if self.min_frames < 4:
            raise ConfigError(f"min_frames must be ≥ 4 (8 points), found {self.min_frames}")
        if self.pair_capacity < self.min_frames:
            raise ConfigError(
                f"pair_capacity ({self.pair_capacity}) must be ≥ min_frames ({self.min_frames})"
            )
        if min(self.local_capacity, self.cluster_local_capacity) < self.local_min_frames:
            raise ConfigError(
                f"local_capacity ({self.local_capacity}) and cluster_local_capacity ({self.cluster_local_capacity}) "
                f"must be ≥ local_min_frames ({self.local_min_frames})"
            )
        if not (min(self.gbp_interval_s, self.cluster_gbp_interval_s, self.census_interval_s) > 0
                and self.gbp_epoch_rounds >= 2 and self.gbp_min_frames >= 1 and self.gbp_keep_epochs >= 1):
            raise ConfigError("gbp_interval_s, cluster_gbp_interval_s and census_interval_s must be > 0, "
                              "gbp_epoch_rounds ≥ 2, gbp_min_frames ≥ 1 and gbp_keep_epochs ≥ 1, found "
                              f"{self.gbp_interval_s}, {self.cluster_gbp_interval_s}, {self.census_interval_s}, "
                              f"{self.gbp_epoch_rounds}, {self.gbp_min_frames}, {self.gbp_keep_epochs}")
        for key in ("gbp_solver", "cluster_gbp_solver"):
            if getattr(self, key) not in ("bp", "chebyshev", "alternate"):
                raise ConfigError(f"{key} must be 'bp', 'chebyshev' or 'alternate', found {getattr(self, key)!r}")
        if self.cheb_gauge not in ("free", "anchored"):
            raise ConfigError(f"cheb_gauge must be 'free' or 'anchored', found {self.cheb_gauge!r}")
        if not (self.cheb_interval_s > 0 and 2 <= self.cheb_iterations <= 255
                and 0 < self.cheb_lambda_min < self.cheb_lambda_max and 0 <= self.cheb_max_missing < 1
                and self.gbp_step_max_m > 0 and self.gbp_step_max_deg > 0):
            raise ConfigError("cheb_interval_s must be > 0, cheb_iterations in 2..255, 0 < cheb_lambda_min < "
                              "cheb_lambda_max, 0 ≤ cheb_max_missing < 1, gbp_step_max_m and gbp_step_max_deg > 0, "
                              f"found {self.cheb_interval_s}, {self.cheb_iterations}, {self.cheb_lambda_min}, "
                              f"{self.cheb_lambda_max}, {self.cheb_max_missing}, {self.gbp_step_max_m}, "
                              f"{self.gbp_step_max_deg}")
        if not self.min_wand_px >= 0:
            raise ConfigError(f"min_wand_px must be ≥ 0, found {self.min_wand_px}")
        if self.faithful_batch < 5:
            raise ConfigError(f"faithful_batch must be ≥ 5, found {self.faithful_batch}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> NodeConfig:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"unknown node config key(s) {', '.join(sorted(unknown))}")
        return cls(**d)
