"""Benchmark: the paper's static experiments on its three cameras (papers/002, Sec. VI-C), camnet's value function
and turns. Consistency: the optimisation from random starting settings, per scene, the mean and standard
deviation of each camera's pan and focal length (the paper's Tables II-III beside them) and whether every target
ends under P̄. Weights: scene 4 with w = [2, 2, 2, 2, 1] and [1, 1, 1, 1, 10], which target gets the
high-resolution view (the paper's Figs. 3-4). Also the optimisation time per image.

The paper gives scene 4's targets only; scenes 1-3 follow its words (1: close together, 2: two bunches,
3: isolated) with positions of camnet's choosing. Pan is quoted from each camera's facing of the floor's middle.

    .venv/bin/python tests/bench/bench_ptz_value.py [--starts 100] [--figures docs/results/tracking]
    The paper's own model (information ∝ F², Eq. 25, Eq. 18's linear tracking term):
    .venv/bin/python tests/bench/bench_ptz_value.py --size-fraction 0 --imaging information --saturation-sd-m 0
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from camnet.sim.track import room_limits
from camnet.tracking.control import SearchParams, optimise_settings
from camnet.tracking.filters import Gaussian
from camnet.tracking.value import Target, ValueModel, ValueParams
from camnet.tracking.views import PtzSetting
from camnet.world.rooms import PIXEL_PITCH_MM, ucr3_cameras

SCENES = {
    1: [(5.5, 5.8), (6.3, 6.1), (6.0, 6.8), (5.2, 6.5), (6.8, 5.6)],
    2: [(3.0, 3.0), (3.6, 3.4), (3.2, 2.5), (9.0, 9.0), (8.5, 9.6)],
    3: [(2.0, 2.0), (10.0, 2.0), (6.0, 6.0), (2.0, 10.0), (10.0, 10.0)],
    4: [(2.5, 6.5), (4.2, 6.2), (3.5, 8.5), (3.0, 9.5), (7.0, 3.0)],  # the paper's
}
PAPER_PAN = {1: ((8.9, 1.1), (2.9, 0.8), (11.3, 0.9)), 2: ((3.4, 0.8), (17.5, 0.5), (9.6, 1.2)),
             3: ((2.7, 0.1), (17.2, 1.1), (9.2, 1.1)), 4: ((9.8, 0.3), (6.9, 0.6), (2.7, 0.7))}
PAPER_F = {1: ((21.4, 0.8), (24.6, 0.9), (23.9, 0.2)), 2: ((25.5, 0.7), (22.4, 0.7), (22.8, 0.6)),
           3: ((22.7, 0.6), (23.3, 0.4), (22.5, 0.1)), 4: ((22.8, 0.2), (22.3, 0.3), (22.3, 0.1))}
PRIOR_SD_M, PRIOR_SPEED_SD_M_S = 1.2, 0.5  # the targets' predicted state: one image after a track update


def targets(scene: int, weights) -> list[Target]:
    P = np.diag([PRIOR_SD_M**2, PRIOR_SD_M**2, PRIOR_SPEED_SD_M_S**2, PRIOR_SPEED_SD_M_S**2])
    return [Target(Gaussian(np.array([x, y, 0.0, 0.0]), P), w) for (x, y), w in zip(SCENES[scene], weights,
                                                                                      strict=True)]


def optimise(model, rng, limits):
    start = [PtzSetting(rng.uniform(*lim.pan_rad), rng.uniform(*lim.tilt_rad), rng.uniform(*lim.zoom))
             for lim in limits]
    t = time.perf_counter()
    res = optimise_settings(model, start, limits, SearchParams(), rng)
    return res, time.perf_counter() - t


def worst_sd(model, settings) -> float:
    J = model.posterior_information([model.term(i, s) for i, s in enumerate(settings)])
    return max(float(np.sqrt(np.linalg.eigvalsh(np.linalg.inv(j[:2, :2])).max())) for j in J)


def write_weights_figure(model, settings, w, out: Path) -> Path:
    """The paper's Figs. 3-4: a top view of the fields of view after the optimisation, each target's posterior
    2σ ellipse."""
    from camnet.sim.plots import _plt
    from camnet.sim.track_plots import top_view
    from camnet.world.rooms import ROOMS

    plt = _plt()
    J = model.posterior_information([model.term(i, s) for i, s in enumerate(settings)])
    tracks = [(x[:2], np.linalg.inv(j[:2, :2])) for x, j in zip(model.x, J, strict=True)]
    fig, ax = plt.subplots(figsize=(5.0, 5.0))
    top_view(ax, model.cameras, settings, ROOMS["ucr3"].floor_m, model.x[:, :2], tracks, np.asarray(w),
             title=f"scene 4, w = {[int(x) if x == int(x) else x for x in w]}")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"weights_{'-'.join(f'{x:g}' for x in w)}.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    print(f"wrote {path}")
    return path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--starts", type=int, default=100)
    ap.add_argument("--size-fraction", type=float, default=0.1)
    ap.add_argument("--sigma-px", type=float, default=2.0)
    ap.add_argument("--imaging", default="pixels")
    ap.add_argument("--saturation-sd-m", type=float, default=ValueParams.saturation_sd_m,
                    help="0 for the paper's Eq. 18 (Σ U_T)")
    ap.add_argument("--figures", type=Path, help="write the weights experiment's top views (PNG) here")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    cams = ucr3_cameras(a.sigma_px, size_fraction=a.size_fraction)
    limits = room_limits(3)
    params = ValueParams(imaging=a.imaging, saturation_sd_m=a.saturation_sd_m)
    rng = np.random.default_rng(a.seed)
    print(f"detector noise σ² = {a.sigma_px}² + ({a.size_fraction} · height px)², imaging {a.imaging}, "
          f"tracking saturates at σ {a.saturation_sd_m} m (0: Eq. 18), "
          f"P̄ = {params.P_bar_m} m, prior σ {PRIOR_SD_M} m; {a.starts} random starts per scene")
    times = []
    for scene in SCENES:
        model = ValueModel(cams, targets(scene, [1.0] * 5), params)
        runs = [optimise(model, rng, limits) for _ in range(a.starts)]
        times += [t for _, t in runs]
        pan = np.degrees([[s.pan_rad for s in r.settings] for r, _ in runs])
        f_mm = np.array([[s.zoom * PIXEL_PITCH_MM for s in r.settings] for r, _ in runs])
        ok = np.mean([worst_sd(model, r.settings) <= params.P_bar_m for r, _ in runs])
        stops = [r.stopped for r, _ in runs]
        v = np.array([r.value for r, _ in runs])
        cells = []
        for i in range(3):
            pp, pf = PAPER_PAN[scene][i], PAPER_F[scene][i]
            cells.append(f"C{i + 1} pan {pan[:, i].mean():6.1f} ± {pan[:, i].std():5.1f}° (paper {pp[0]} ± {pp[1]}), "
                         f"F {f_mm[:, i].mean():5.1f} ± {f_mm[:, i].std():4.1f} mm (paper {pf[0]} ± {pf[1]})")
        print(f"scene {scene}: " + "; ".join(cells) + f"; every target under P̄ in {ok:.0%} of the starts; "
              f"stopped at the optimum {stops.count('optimum')}/{len(stops)}; V within 1 % of the best start's in "
              f"{np.mean(v >= v.max() - 0.01 * abs(v.max())):.0%}", flush=True)
    print(f"optimisation time per image: median {np.median(times):.2f} s, max {np.max(times):.2f} s "
          f"(the paper's timeline at 1 image/s leaves under 1 s)")
    for w in ([2.0, 2.0, 2.0, 2.0, 1.0], [1.0, 1.0, 1.0, 1.0, 10.0]):
        model = ValueModel(cams, targets(4, w), params)
        runs = [optimise(model, rng, limits)[0] for _ in range(max(4, a.starts // 10))]
        best = max(runs, key=lambda r: r.value)
        terms = [model.term(i, s) for i, s in enumerate(best.settings)]
        U = model.imaging_utility(model.tracking_utility(model.posterior_information(terms)), terms)
        who = [f"C{i + 1} {s.zoom * PIXEL_PITCH_MM:.1f} mm" for i, s in enumerate(best.settings)]
        px = np.max([t.pixels * (t.p_view > 0.5) for t in terms], axis=0)
        print(f"weights {w}: imaging utility per target {np.round(U, 2).tolist()} (target 5: {U[4]:.2f}); "
              f"largest image of each target {np.round(px).astype(int).tolist()} px; "
              f"worst σ {worst_sd(model, best.settings):.2f} m; {', '.join(who)} (best of {len(runs)} starts)")
        if a.figures is not None:
            write_weights_figure(model, best.settings, w, a.figures)


if __name__ == "__main__":
    main()
