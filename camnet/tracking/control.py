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
paper's Fig. 2 runs out (``clock`` and ``deadline_s``, injected: the search itself reads no clock).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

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
    """Eqs. 20-24: β over the cameras — how well each camera's horizontal observation direction of the
    worst-tracked target lines up with that target's least-informed direction. ``exclude`` (the camera that just
    searched) gets 0; all zero (nobody aligned) is uniform over the others."""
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
            h = n1[:2]
            norm = np.linalg.norm(h)
            alpha[i] = abs(h @ m2) / norm if norm > 0 else 0.0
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


def best_response(model: ValueModel, i: int, settings: list[PtzSetting], terms: list[CameraTerm],
                  limits: PtzLimits, params: SearchParams) -> tuple[PtzSetting, CameraTerm, float, int, bool]:
    """Camera i's best setting with the others fixed: (setting, its term, V, evaluations, moved)."""
    current, term = settings[i], terms[i]
    others = terms[:i] + terms[i + 1:]
    best_v = model.value([*others, term])
    n_eval = 1
    start = current
    axes = {"pan_rad": np.linspace(*limits.pan_rad, params.grid_pan),
            "tilt_rad": np.linspace(*limits.tilt_rad, params.grid_tilt),
            "zoom": np.geomspace(*limits.zoom, params.grid_zoom)}
    P, T, Z = np.meshgrid(*(axes[k] if k in params.optimise else [getattr(current, k)] for k in PARAMS),
                          indexing="ij")
    v_grid = model.values_many(others, model.terms_many(i, P.ravel(), T.ravel(), Z.ravel()))
    n_eval += v_grid.size
    k = int(np.argmax(v_grid))
    if v_grid[k] > best_v:
        current = PtzSetting(float(P.ravel()[k]), float(T.ravel()[k]), float(Z.ravel()[k]))
        term = model.term(i, current)
        best_v = model.value([*others, term])
    for _ in range(params.sweeps):
        swept = False
        for name in params.optimise:
            lo, hi = getattr(limits, name)

            def neg_value(v: float, name=name, base=current) -> float:
                return -model.value([*others, model.term(i, replace(base, **{name: float(v)}))])

            xs = np.linspace(lo, hi, params.grid)
            cols = {n: np.full(len(xs), getattr(current, n)) for n in PARAMS}
            cols[name] = xs
            k = int(np.argmax(model.values_many(others, model.terms_many(i, cols["pan_rad"], cols["tilt_rad"],
                                                                          cols["zoom"]))))
            a, b = xs[max(k - 1, 0)], xs[min(k + 1, len(xs) - 1)]
            res = minimize_scalar(neg_value, bounds=(a, b), method="bounded",
                                  options={"xatol": 0.25 * params.tol(name)})
            n_eval += len(xs) + int(res.nfev)
            if -res.fun > best_v and abs(res.x - getattr(current, name)) > 0.5 * params.tol(name):
                changed = abs(res.x - getattr(current, name)) > params.tol(name)
                current = replace(current, **{name: float(res.x)})
                term = model.term(i, current)
                best_v = model.value([*others, term])
                n_eval += 1
                swept = swept or changed
        if not swept:
            break
    moved = any(abs(getattr(current, k) - getattr(start, k)) > params.tol(k) for k in PARAMS)
    return current, term, best_v, n_eval, moved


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
    while turns < params.max_turns:
        if clock is not None and deadline_s is not None and clock() >= deadline_s:
            stopped = "deadline"
            break
        settings[i], terms[i], value, k, moved = best_response(model, i, settings, terms, limits[i], params)
        n_eval += k
        turns += 1
        visited.append(i)
        settled = {i} if moved else settled | {i}
        if len(settled) == C:
            stopped = "optimum"
            break
        i = order(model, terms, settings, i, rng)
    return SearchResult(settings, value, turns, n_eval, stopped, visited)
