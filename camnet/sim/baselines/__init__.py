"""The paper's baselines, run by the simulator beside the product approaches (camnet.node): `faithful` (the
paper's Alg. 1-3 as written), `cluster-faithful` (its Alg. 4-5 with that calibration), `offline` (collect
everything, calibrate at the end) and `centralized` (every sighting routed to a base station that solves).
They implement the same brain contract, so the simulator drives them as it drives the product nodes."""

from __future__ import annotations

from dataclasses import dataclass, fields

from camnet.errors import ConfigError

BASELINES = ("faithful", "cluster-faithful", "offline", "centralized")


@dataclass(frozen=True)
class BaselineConfig:
    """Parameters only the baselines have (`--node-param baseline.KEY=VALUE`)."""

    faithful_batch: int = 9  # faithful: |C^{i,k}| > faithful_batch - 1 unused correspondences trigger an estimate
    sink: int = 0  # centralized: the base station's node
    solve_interval_s: float = 60.0  # centralized: the base station solves this often
    beacon_interval_s: float = 30.0  # centralized: routing beacons this often
    forward_buffer: int = 2000  # centralized: measurements a node holds while it has no route

    def __post_init__(self) -> None:
        if self.faithful_batch < 5:
            raise ConfigError(f"baseline.faithful_batch must be ≥ 5, found {self.faithful_batch}")
        if not (self.solve_interval_s > 0 and self.beacon_interval_s > 0 and self.forward_buffer >= 1
                and self.sink >= 0):
            raise ConfigError("baseline.solve_interval_s and beacon_interval_s must be > 0, forward_buffer ≥ 1, "
                              f"sink ≥ 0, found {self.solve_interval_s}, {self.beacon_interval_s}, "
                              f"{self.forward_buffer}, {self.sink}")

    @classmethod
    def build(cls, values: dict) -> BaselineConfig:
        names = {f.name: f for f in fields(cls)}
        kw = {}
        for k, v in values.items():
            if k not in names:
                raise ConfigError(f"unknown baseline parameter 'baseline.{k}'; known: "
                                  + ", ".join(f"baseline.{n}" for n in names))
            tp = float if names[k].type in ("float", float) else int
            if isinstance(v, bool) or not isinstance(v, (int, float)) or (tp is int and not isinstance(v, int)):
                raise ConfigError(f"baseline.{k} must be {tp.__name__}, found {v!r}")
            kw[k] = tp(v)
        return cls(**kw)
