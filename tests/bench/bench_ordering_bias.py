"""Benchmark: where the biased camera ordering of papers/002 (Eqs. 20-24) sends the turns in a hall of ten cameras.

The hall10 room's cameras at their wide setting, ten targets placed uniformly at random on its floor (priors
σ = 0.55 m): β over the cameras (`control.alignment_weights`, Eq. 23's α), its correlation with each camera's
horizontal range to the worst-tracked target, and how many distinct cameras nine draws from it visit (each draw
excluding the camera before, as the turns do); beside the same with α normalised by |N₁ₕ|, a unit observation
direction; and which way the worst target's least-informed direction runs. Sequential turns visit nine.

    .venv/bin/python tests/bench/bench_ordering_bias.py [--draws 200] [--seed 1]
"""

from __future__ import annotations

import argparse

import numpy as np

from camnet.sim.track import room_wide
from camnet.tracking.control import alignment_weights
from camnet.tracking.filters import Gaussian
from camnet.tracking.motion import POS
from camnet.tracking.value import Target, ValueModel, ValueParams
from camnet.world.rooms import ROOMS, room_cameras


def normalised_weights(model: ValueModel, terms, settings, exclude) -> tuple[np.ndarray, np.ndarray]:
    """β with α = |N̂₁ₕ · m₂| (unit N₁ₕ), and each camera's horizontal range to the worst target."""
    jbar = model.worst_target(terms)
    m2 = np.linalg.eigh(model.posterior_information(terms)[jbar][POS, POS])[1][:, 0]
    alpha, rng_m = np.zeros(len(model.cameras)), np.zeros(len(model.cameras))
    for i, cam in enumerate(model.cameras):
        T = cam.model.T_world_cam(settings[i].pan_rad, settings[i].tilt_rad)
        d = cam.points(model.x[jbar])[0] - T[:3, 3]
        n1 = np.cross(T[:3, 1], d)[:2]  # Eq. 11's N₁ (r₂ × d), horizontal part
        alpha[i] = abs(n1 @ m2) / np.linalg.norm(n1)
        rng_m[i] = np.linalg.norm(d[:2])
    if exclude is not None:
        alpha[exclude] = 0.0
    return alpha / alpha.sum(), rng_m


def visits(weights, rng: np.random.Generator, turns: int = 9) -> int:
    last, seen = None, set()
    for _ in range(turns):
        last = int(rng.choice(len(weights(None)), p=weights(last)))
        seen.add(last)
    return len(seen)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--draws", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    cams = room_cameras("hall10", 2.0, size_fraction=0.1)
    (x0, x1), (y0, y1) = ROOMS["hall10"].walk_area_m()
    settings = room_wide(len(cams))
    rng = np.random.default_rng(a.seed)
    corr = {"eq23": [], "unit": []}
    seen = {"eq23": [], "unit": []}
    across = []  # |m₂ · y|: how much of the worst target's least-informed direction runs across the hall
    for _ in range(a.draws):
        targets = [Target(Gaussian(np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), 0.0, 0.0]),
                                   np.diag([0.3, 0.3, 0.5, 0.5]))) for _ in range(10)]
        m = ValueModel(cams, targets, ValueParams())
        terms = [m.term(i, s) for i, s in enumerate(settings)]
        b_unit, rng_m = normalised_weights(m, terms, settings, None)
        jbar = m.worst_target(terms)
        across.append(abs(np.linalg.eigh(m.posterior_information(terms)[jbar][POS, POS])[1][1, 0]))
        corr["eq23"].append(np.corrcoef(alignment_weights(m, terms, settings, None), rng_m)[0, 1])
        corr["unit"].append(np.corrcoef(b_unit, rng_m)[0, 1])
        seen["eq23"].append(visits(lambda last, m=m, terms=terms: alignment_weights(m, terms, settings, last), rng))
        seen["unit"].append(visits(lambda last, m=m, terms=terms: normalised_weights(m, terms, settings, last)[0],
                                   rng))
    print(f"the worst target's least-informed direction m₂: |m₂ · y| (across the hall) median "
          f"{np.median(across):.2f}, above cos 45° in {np.mean(np.array(across) > np.sqrt(0.5)):.0%} of the draws")
    for k, name in (("eq23", "Eq. 23 (N₁ₕ as it is)"), ("unit", "α normalised by |N₁ₕ|")):
        print(f"{name}: β's correlation with the range to the worst target median {np.median(corr[k]):.2f}; "
              f"nine draws visit {np.mean(seen[k]):.2f} distinct cameras of {len(cams)} (mean)")


if __name__ == "__main__":
    main()
