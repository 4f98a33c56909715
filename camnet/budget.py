"""The radio-power budget of one node (docs/daemon.md, "Radio-power budget").

The transport counts every message's bits (payload + per-message overhead) and converts them to energy with
the simulator's first-order radio model (camnet.transport.memory). This module turns a budget — energy per
hour, or in total — into decisions the daemon applies before the budget is exceeded:

* publish a measurement only when the bucket holds its cost plus twice the reserve: the band between the
  reserve and twice it is left to receptions and estimates;
* receivers off (no data subscriptions) while the bucket is below the reserve, on again at twice it;
* tell the brains how much of the bucket is left (`headroom()`, in a `RadioBudget` event): the cluster node
  declines the head role below half of it, a node leaves the factor solve below `factors.min_headroom`.

Per hour it is a token bucket: it fills at `energy_j_per_hour / 3600` J/s up to `burst_s` seconds' worth,
and every joule spent (sent or received) is taken out, so over any interval T the node spends at most
rate·T + burst. In total it is what is left of `energy_j_total`. Pure: the caller passes times and the
energy counters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from camnet.errors import ConfigError


def _finite_number(v) -> bool:
    """An int or float (not a bool) in the float range: a config value the budget can compute with."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    return abs(v) < 2**1023 if isinstance(v, int) else math.isfinite(v)


@dataclass(frozen=True)
class BudgetConfig:
    energy_j_per_hour: float | None = None
    energy_j_total: float | None = None
    burst_s: float = 30.0  # bucket size, seconds of the hourly rate
    reserve_fraction: float = 0.25  # of the bucket, kept for estimates and control messages

    def __post_init__(self) -> None:
        for k in ("energy_j_per_hour", "energy_j_total", "burst_s", "reserve_fraction"):
            v = getattr(self, k)
            if v is not None and not _finite_number(v):
                raise ConfigError(f"{k} must be a finite number, found {v!r:.60}", where=f"budget.{k}")
        for k in ("energy_j_per_hour", "energy_j_total"):
            v = getattr(self, k)
            if v is not None and not v > 0:
                raise ConfigError(f"{k} must be a number > 0, found {v!r}", where=f"budget.{k}")
        if self.energy_j_per_hour is not None and self.energy_j_total is not None:
            raise ConfigError("give energy_j_per_hour or energy_j_total, not both", where="budget")
        if not self.burst_s > 0:
            raise ConfigError(f"burst_s must be > 0, found {self.burst_s}", where="budget.burst_s")
        if not 0.0 <= self.reserve_fraction < 1.0:
            raise ConfigError(f"reserve_fraction must be in [0, 1), found {self.reserve_fraction}",
                              where="budget.reserve_fraction")

    @property
    def enabled(self) -> bool:
        return self.energy_j_per_hour is not None or self.energy_j_total is not None


class Budget:
    def __init__(self, config: BudgetConfig, t_s: float, spent_j: float = 0.0) -> None:
        self.config = config
        self.t_start_s = t_s
        self._t_last = t_s
        self._spent_last = spent_j
        self.spent_j = spent_j
        self.capacity_j = self._capacity()
        self.tokens_j = self.capacity_j if config.energy_j_total is None else config.energy_j_total - spent_j
        self.throttled = 0  # measurements not published to stay within the budget
        self.receivers_off_s = 0.0
        self._receivers_on = True

    def _capacity(self) -> float:
        c = self.config
        if c.energy_j_per_hour is not None:
            return c.energy_j_per_hour / 3600.0 * c.burst_s
        if c.energy_j_total is not None:
            return c.energy_j_total
        return math.inf

    @property
    def rate_j_per_s(self) -> float:
        c = self.config
        return 0.0 if c.energy_j_per_hour is None else c.energy_j_per_hour / 3600.0

    def update(self, t_s: float, spent_j: float) -> None:
        """Take the energy spent since the last call out of the bucket; refill by the elapsed time."""
        dt = max(0.0, t_s - self._t_last)
        if not self._receivers_on:
            self.receivers_off_s += dt
        used = max(0.0, spent_j - self._spent_last)
        self._t_last, self._spent_last, self.spent_j = t_s, spent_j, spent_j
        if not self.config.enabled:
            return
        if self.config.energy_j_per_hour is not None:
            self.tokens_j = min(self.capacity_j, self.tokens_j + self.rate_j_per_s * dt) - used
        else:
            self.tokens_j = self.config.energy_j_total - spent_j

    @property
    def reserve_j(self) -> float:
        return self.config.reserve_fraction * self.capacity_j

    def may_publish(self, cost_j: float) -> bool:
        if not self.config.enabled:
            return True
        # measurements leave the band between the reserve and twice it to receptions and estimates
        ok = self.tokens_j - cost_j >= self._on_threshold_j()
        if not ok:
            self.throttled += 1
        return ok

    def receivers_on(self) -> bool:
        """Measurement receivers on? Off while the bucket is below the reserve, back on above twice it."""
        if self.config.enabled:
            if self._receivers_on and self.tokens_j < self.reserve_j:
                self._receivers_on = False
            elif not self._receivers_on and self.tokens_j >= self._on_threshold_j():
                self._receivers_on = True
        return self._receivers_on

    def _on_threshold_j(self) -> float:
        return min(2 * self.reserve_j, 0.9 * self.capacity_j)

    def headroom(self) -> float:
        """The fraction of the bucket left (1.0 without a budget): what the brains see of it."""
        if not self.config.enabled:
            return 1.0
        return float(min(1.0, max(0.0, self.tokens_j / self.capacity_j)))

    def allowed_j(self, t_s: float) -> float:
        """The most the node may have spent by t_s since it started counting (what "within budget" means)."""
        c = self.config
        if c.energy_j_per_hour is not None:
            return self.rate_j_per_s * (t_s - self.t_start_s) + self.capacity_j
        if c.energy_j_total is not None:
            return c.energy_j_total
        return math.inf

    def status(self, t_s: float) -> dict:
        c = self.config
        d = {
            "enabled": c.enabled,
            "spent_j": self.spent_j,
            "energy_j_per_hour": c.energy_j_per_hour,
            "energy_j_total": c.energy_j_total,
            "throttled_measurements": self.throttled,
            "receivers_off_s": self.receivers_off_s,
        }
        if c.enabled:
            d.update(remaining_j=self.tokens_j, allowed_j=self.allowed_j(t_s),
                     within=self.spent_j <= self.allowed_j(t_s) + 1e-12,
                     limiting=self.throttled > 0 or self.receivers_off_s > 0)
        return d

    def to_json(self) -> dict:
        return {"t_start_s": self.t_start_s, "tokens_j": _fin(self.tokens_j), "throttled": self.throttled,
                "receivers_off_s": self.receivers_off_s}

    def restore(self, d: dict, t_s: float, spent_j: float) -> None:
        self.t_start_s = float(d.get("t_start_s", t_s))
        tok = d.get("tokens_j")
        if tok is not None and self.config.energy_j_per_hour is not None:
            self.tokens_j = min(self.capacity_j, float(tok))
        self.throttled = int(d.get("throttled", 0))
        self.receivers_off_s = float(d.get("receivers_off_s", 0.0))
        self._t_last, self._spent_last, self.spent_j = t_s, spent_j, spent_j
        self.update(t_s, spent_j)


def _fin(x: float):
    return float(x) if math.isfinite(x) else None
