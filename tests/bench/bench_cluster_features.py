"""Cluster calibration from point tracks (camnet/calib/features.py): accuracy, reprojection RMS, run time and the
covariance's honesty (NEES) on the synthetic clusters of tests/calib/test_features.py. Prints figures; not a
pass/fail test.

    .venv/bin/python tests/bench/bench_cluster_features.py                  # timing grid + accuracy + NEES
    .venv/bin/python tests/bench/bench_cluster_features.py --nees-seeds 40 --init factorisation

Timing grid: 3 and 6 cameras × 500 and 2000 points, focal lengths unknown (guessed within ±25 %), 0.5 px noise,
5 % outlier tracks. Accuracy: after a similarity fit of the reconstructed points to the truth, the worst camera's
centre error (% of the scene's bounding-box diagonal), rotation error (deg) and focal error (%). NEES: θ minus the
truth expressed in the estimate's gauge, eᵀ Λ e, averaged over seeds and divided by its dof (7m − 7 unknown f,
6m − 7 known f); 1 is honest.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calib"))

from test_features import errors, make_cluster, priors, truth_theta

from camnet.calib.features import ClusterOptions, solve_cluster
from camnet.errors import CalibrationError


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3, help="seeds per cell of the timing grid")
    ap.add_argument("--nees-seeds", type=int, default=20)
    ap.add_argument("--init", default="incremental", choices=["incremental", "factorisation"])
    args = ap.parse_args()
    opt = ClusterOptions(init=args.init)

    print(f"init={args.init}; unknown f (guess ±25 %), 0.5 px noise, 5 % outlier tracks")
    print(f"{'cams':>4} {'pts':>5} {'sightings':>9} {'time_s':>7} {'centre_%':>8} {'rot_deg':>8} {'f_%':>6} "
          f"{'rms_px':>7} {'sigma_px':>8} {'fail':>4}")
    for m in (3, 6):
        for p in (500, 2000):
            ts, ce, re, fe, rms, sig, fails, nobs = [], [], [], [], [], [], 0, 0
            for seed in range(args.seeds):
                cl = make_cluster(m, p, 1000 + 17 * seed + m, outlier_frac=0.05)
                t0 = time.perf_counter()
                try:
                    sol = solve_cluster(cl.tracks, priors(cl, seed=seed), 0, options=opt)
                except CalibrationError:
                    fails += 1
                    continue
                ts.append(time.perf_counter() - t0)
                e = errors(cl, sol)
                ce.append(e["centre_pct"])
                re.append(e["rot_deg"])
                fe.append(e["f_pct"])
                rms.append(sol.estimate.rms_px)
                sig.append(sol.sigma_px)
                nobs = len(cl.tracks)
            med = statistics.median
            if ts:
                print(f"{m:>4} {p:>5} {nobs:>9} {med(ts):>7.2f} {max(ce):>8.3f} {max(re):>8.3f} {max(fe):>6.3f} "
                      f"{med(rms):>7.3f} {med(sig):>8.3f} {fails:>4}")

    for known in (False, True):
        ratios, fails = [], 0
        for seed in range(args.nees_seeds):
            cl = make_cluster(4, 300, 5000 + seed)
            try:
                est = solve_cluster(cl.tracks, priors(cl, known=known, seed=seed), 0, options=opt).estimate
            except CalibrationError:
                fails += 1
                continue
            e = (est.theta - truth_theta(cl, est)).ravel()
            dof = (6 if known else 7) * len(est.cameras) - 7
            ratios.append((e @ est.info @ e, dof))
        nees = np.array(ratios)
        print(f"NEES / dof over {len(nees)} seeds (4 cameras, 300 points, {'known' if known else 'unknown'} f): "
              f"{nees[:, 0].mean() / nees[:, 1].mean():.3f}  (median {np.median(nees[:, 0] / nees[:, 1]):.3f}, "
              f"failures {fails})")


if __name__ == "__main__":
    main()
