"""Choosing every camera's pan, tilt and zoom for the next image (papers/002, Secs. V-VI): cameras take turns;
the camera whose turn it is maximises the value V(a) over its own setting with the others' held fixed, one
parameter at a time, then hands the turn to a camera drawn with the biased probabilities of Eqs. 20-24.

V is multimodal in a camera's setting (a peak per group of targets, and pan, tilt and zoom interact: a wider
view at another pan may see more), so a turn starts from the best of a grid over the camera's whole range of pan,
tilt and zoom (``grid_pan`` × ``grid_tilt`` × ``grid_zoom`` settings, evaluated at once), then refines one
parameter at a time with the paper's golden-section search: SciPy's bounded Brent method (golden-section steps,
parabolic ones where the function allows; `scipy.optimize.minimize_scalar`) inside the bracket of the best of
``grid`` values along that parameter. A camera keeps its current setting unless the search finds a better one,
so every turn raises V or leaves it.

The turns stop when the optimum is reached (every camera has had a turn since the last one that changed a setting
by more than its tolerance, and none changed anything), after ``max_turns``, or when the time budget of the
paper's Fig. 2 runs out (``clock`` and ``deadline_s``, injected: nothing here reads a clock of its own). The
budget bounds a turn too: its evaluations go in pieces (the joint grid in rows of pan, each golden-section step),
and a piece starts only if it would end before the deadline at the slowest time the same kind of piece has taken
(`TimeBudget`), so a turn that starts with time left ends by the deadline with the best setting it has found.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
from scipy.optimize import minimize_scalar

from camnet.tracking.motion import POS
from camnet.tracking.value import CameraTerm, ValueModel
from camnet.tracking.views import PtzSetting

PARAMS = ("pan_rad", "tilt_rad", "zoom")


@dataclass(frozen=True)
class PtzLimits:
    """A head's reachable settings (radians; zoom in the model's zoom unit)."""

    pan_rad: tuple[float, float]
    tilt_rad: tuple[float, float]
    zoom: tuple[float, float]

    def clip(self, s: PtzSetting) -> PtzSetting:
        return PtzSetting(*(float(np.clip(getattr(s, k), *getattr(self, k))) for k in PARAMS))


@dataclass(frozen=True)
class SearchParams:
    tol_pan_rad: float = np.radians(1.0)  # the paper's ρ̃ = 1°
    tol_tilt_rad: float = np.radians(1.0)
    tol_zoom: float = 1.0  # in the model's zoom unit (focal pixels for a focal-length zoom)
    sweeps: int = 1  # passes over (pan, tilt, zoom) in one turn, after the joint grid
    grid: int = 16  # values per parameter that bracket the golden-section search
    grid_pan: int = 25  # the joint grid a turn starts from
    grid_tilt: int = 9
    grid_zoom: int = 8  # spaced evenly in log zoom
    max_turns: int = 60
    optimise: tuple[str, ...] = PARAMS  # the parameters a camera searches (e.g. pan and zoom at a fixed tilt)

    def tol(self, name: str) -> float:
        return {"pan_rad": self.tol_pan_rad, "tilt_rad": self.tol_tilt_rad, "zoom": self.tol_zoom}[name]


def alignment_weights(model: ValueModel, terms: list[CameraTerm], settings: list[PtzSetting],
                      exclude: int | None) -> np.ndarray:
    """Eqs. 20-24: β over the cameras — how well each camera's horizontal observation vector of the
    worst-tracked target (Eq. 11's N₁, not normalised) lines up with that target's least-informed direction.
    ``exclude`` (the camera that just searched) gets 0; all zero (nobody aligned) is uniform over the others."""
    C = len(model.cameras)
    if not len(model.targets):
        alpha = np.ones(C)
    else:
        jbar = model.worst_target(terms)
        J_pp = model.posterior_information(terms)[jbar][POS, POS]
        _, vecs = np.linalg.eigh(J_pp)
        m2 = vecs[:, 0]  # the least information (the paper's σ₂ direction)
        alpha = np.zeros(C)
        for i, cam in enumerate(model.cameras):
            T = cam.model.T_world_cam(settings[i].pan_rad, settings[i].tilt_rad)
            p_cam = T[:3, :3].T @ (cam.points(model.x[jbar])[0] - T[:3, 3])
            n1 = T[:3, :3] @ np.array([p_cam[2], 0.0, -p_cam[0]])  # Eq. 11's N₁, in the world frame
            alpha[i] = abs(n1[:2] @ m2)  # Eq. 23: N₁'s horizontal component as it is (its length ~ the range)
    if exclude is not None:
        alpha[exclude] = 0.0
    if alpha.sum() <= 0:
        alpha = np.ones(C)
        if exclude is not None and C > 1:
            alpha[exclude] = 0.0
    return alpha / alpha.sum()


Ordering = Callable[[ValueModel, list[CameraTerm], list[PtzSetting], int | None, np.random.Generator], int]


def biased_order(model, terms, settings, last, rng) -> int:
    """The paper's biased probabilistic camera ordering: the next camera drawn from β."""
    return int(rng.choice(len(model.cameras), p=alignment_weights(model, terms, settings, last)))


@dataclass
class SearchResult:
    settings: list[PtzSetting]
    value: float
    turns: int
    evaluations: int
    stopped: str  # "optimum", "max_turns" or "deadline"
    order: list[int] = field(default_factory=list)


class _OutOfTimeError(Exception):
    """The next piece of a turn's search would end past the deadline."""


class TimeBudget:
    """The time a turn has: ``clock`` (seconds, the deadline's scale) and ``deadline_s``. The search's pieces are
    batches of settings evaluated at once (a row of the joint grid, a bracketing line) and single evaluations (the
    golden-section steps); a piece starts only if the clock, plus its duration at the slowest time per setting its
    kind has taken so far, plus one single evaluation at the slowest (the setting a cut turn keeps is evaluated
    once more), is before the deadline. ``spent`` carries those times over from earlier turns (a node's own: its
    processor's speed); None for ``clock`` or ``deadline_s``: no bound."""

    def __init__(self, clock: Callable[[], float] | None = None, deadline_s: float | None = None,
                 spent: dict[str, float] | None = None) -> None:
        self.clock = clock if deadline_s is not None else None
        self.deadline_s = deadline_s
        self.spent = {} if spent is None else spent  # kind → the slowest seconds per setting evaluated
        self.cut = False  # a piece was not started for want of time

    def left(self) -> bool:
        """Some time is left at all."""
        return self.clock is None or self.clock() < self.deadline_s

    def per_setting_s(self, kind: str) -> float:
        return self.spent.get(kind, 0.0)

    def run(self, kind: str, work: Callable[[], float | np.ndarray], settings: int = 1, check: bool = True):
        """``work()``, evaluating ``settings`` settings, timed as a piece of ``kind``; unless ``check`` is False
        only if it is expected to end in time (else `_OutOfTimeError`)."""
        if self.clock is None:
            return work()
        t0 = self.clock()
        if check and t0 + settings * self.per_setting_s(kind) + self.per_setting_s("point") >= self.deadline_s:
            self.cut = True
            raise _OutOfTimeError
        out = work()
        self.spent[kind] = max(self.spent.get(kind, 0.0), (self.clock() - t0) / settings)
        return out


class Response(NamedTuple):
    """A camera's turn: its setting, the setting's term, V with it, the settings evaluated, whether the setting
    changed by more than the tolerance, and whether the time budget cut the search short."""

    setting: PtzSetting
    term: CameraTerm
    value: float
    evaluations: int
    moved: bool
    cut: bool = False


def best_response(model: ValueModel, i: int, settings: list[PtzSetting], terms: list[CameraTerm],
                  limits: PtzLimits, params: SearchParams, budget: TimeBudget | None = None) -> Response:
    """Camera i's best setting with the others fixed; within ``budget`` (the best found when it runs out)."""
    budget = budget or TimeBudget()
    current, term = settings[i], terms[i]
    others = terms[:i] + terms[i + 1:]
    best_v = budget.run("point", lambda: model.value([*others, term]), check=False)  # times one evaluation
    n_eval = 1
    start = current
    axes = {"pan_rad": np.linspace(*limits.pan_rad, params.grid_pan),
            "tilt_rad": np.linspace(*limits.tilt_rad, params.grid_tilt),
            "zoom": np.geomspace(*limits.zoom, params.grid_zoom)}
    held = model.held(others)  # the others' share of V, once for every candidate of the turn
    # the joint grid, a row of pan at a time (the pieces the budget counts): each row's poses (tilt) times zooms
    ax = [axes[k] if k in params.optimise else np.array([getattr(current, k)]) for k in PARAMS]
    v_grid = np.full((len(ax[0]), len(ax[1]), len(ax[2])), -np.inf)
    for r, pan in enumerate(ax[0]):
        try:
            v_grid[r] = budget.run("batch", lambda pan=pan: model.values_many(
                held, model.terms_many(i, pan, ax[1][:, None], ax[2][None, :])), v_grid[r].size).reshape(
                v_grid.shape[1:])
        except _OutOfTimeError:
            break  # the best of the rows evaluated
        n_eval += v_grid[r].size
    P, T, Z = np.meshgrid(*ax, indexing="ij")
    k = int(np.argmax(v_grid))
    if v_grid.ravel()[k] > best_v:
        current = PtzSetting(float(P.ravel()[k]), float(T.ravel()[k]), float(Z.ravel()[k]))
        term = model.term(i, current)
        best_v = model.value([*others, term])
    try:
        if budget.cut:
            raise _OutOfTimeError
        for _ in range(params.sweeps):
            swept = False
            for name in params.optimise:
                lo, hi = getattr(limits, name)
                best_x = [getattr(current, name), best_v]  # the best point of the search so far
                points = [0]

                def neg_value(v: float, name=name, base=current, best_x=best_x, points=points) -> float:
                    val = budget.run("point", lambda: model.value([*others, model.term(i, replace(base, **{
                        name: float(v)}))]))
                    points[0] += 1
                    if val > best_x[1]:
                        best_x[:] = [float(v), val]
                    return -val

                xs = np.linspace(lo, hi, params.grid)
                cols = {n: np.full(len(xs), getattr(current, n)) for n in PARAMS}
                cols[name] = xs
                k = int(np.argmax(budget.run("batch", lambda cols=cols: model.values_many(
                    held, model.terms_many(i, cols["pan_rad"], cols["tilt_rad"], cols["zoom"])), len(xs))))
                n_eval += len(xs)
                a, b = xs[max(k - 1, 0)], xs[min(k + 1, len(xs) - 1)]
                try:
                    res = minimize_scalar(neg_value, bounds=(a, b), method="bounded",
                                          options={"xatol": 0.25 * params.tol(name)})
                    x, v = float(res.x), -float(res.fun)
                except _OutOfTimeError:
                    x, v = best_x  # the search cut short: its best point so far
                n_eval += points[0]
                if v > best_v and abs(x - getattr(current, name)) > 0.5 * params.tol(name):
                    changed = abs(x - getattr(current, name)) > params.tol(name)
                    current = replace(current, **{name: x})
                    term = model.term(i, current)
                    best_v = model.value([*others, term])
                    n_eval += 1
                    swept = swept or changed
                if budget.cut:
                    raise _OutOfTimeError
            if not swept:
                break
    except _OutOfTimeError:
        pass  # the deadline: the best setting found so far
    moved = any(abs(getattr(current, k) - getattr(start, k)) > params.tol(k) for k in PARAMS)
    return Response(current, term, best_v, n_eval, moved, budget.cut)


def optimise_settings(model: ValueModel, start: list[PtzSetting], limits: list[PtzLimits], params: SearchParams,
                      rng: np.random.Generator, order: Ordering = biased_order, first: int | None = None,
                      clock: Callable[[], float] | None = None, deadline_s: float | None = None) -> SearchResult:
    """The turns of Sec. V from ``start``; the first camera is ``first`` or drawn from β."""
    settings = [lim.clip(s) for lim, s in zip(limits, start, strict=True)]
    terms = [model.term(i, s) for i, s in enumerate(settings)]
    n_eval = len(terms)
    i = first if first is not None else order(model, terms, settings, None, rng)
    settled: set[int] = set()  # cameras whose turn found nothing to change since the last change
    turns, visited, stopped = 0, [], "max_turns"
    value = model.value(terms)
    C = len(settings)
    budget = TimeBudget(clock, deadline_s)  # shared by the turns: each kind's mean duration carries over
    while turns < params.max_turns:
        if not budget.left():
            stopped = "deadline"
            break
        settings[i], terms[i], value, k, moved, cut = best_response(model, i, settings, terms, limits[i], params,
                                                                    budget)
        n_eval += k
        turns += 1
        visited.append(i)
        if cut:
            stopped = "deadline"
            break
        settled = {i} if moved else settled | {i}
        if len(settled) == C:
            stopped = "optimum"
            break
        i = order(model, terms, settings, i, rng)
    return SearchResult(settings, value, turns, n_eval, stopped, visited)
