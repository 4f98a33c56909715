"""Feature digests and matching on synthetic corner pairs: digest length L, time per digest and per match, and the
edge score on related pairs (two views of one textured corner, baselines 0.5–2.5 m) against unrelated ones (two
independent textures), for several (M, K, c), both descriptor spaces, a few ratios and both strengths.

    OMP_NUM_THREADS=1 PYTHONPATH=. python tests/bench/bench_digest.py [--pairs 8]

Prints figures; it asserts nothing. About a minute on one core (OMP_NUM_THREADS=1: NumPy's BLAS threads only
compete for the cores on small matrices).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "vision"))

from textured_pair import corner_pair

from camnet import wire
from camnet.vision.digest import DigestOptions, build_digest, digest_length_bytes, extract_features
from camnet.vision.matching import match_digest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=8, help="related and unrelated pairs each")
    args = ap.parse_args()

    print("L in bytes, 143 + 132 K + M (K + 4):")
    for m, k in ((256, 24), (50, 32), (100, 16), (200, 8), (128, 16), (300, 8)):
        print(f"  M={m:4d} K={k:3d}  L={digest_length_bytes(m, k):6d}")

    baselines = np.linspace(0.5, 2.5, args.pairs)
    t_extract, images = [], []
    for i in range(args.pairs):
        for related in (True, False):
            p = corner_pair(100 + i, related=related, baseline_m=float(baselines[i]))
            t0 = time.perf_counter()
            f0 = extract_features(p.image0)
            t_extract.append(time.perf_counter() - t0)
            f1 = extract_features(p.image1)
            images.append((related, float(baselines[i]), p, f0, f1))
    print(f"SIFT + strength per 640×480 image: {1e3 * np.median(t_extract):.0f} ms (median), "
          f"{np.mean([len(x[3]) for x in images]):.0f} features")

    configs = [DigestOptions()]
    configs += [DigestOptions(ratio=r, descriptor_space=s) for r in (0.6, 0.7, 0.8, 0.9)
                for s in ("project", "reconstruct") if (r, s) != (0.7, "project")]
    configs += [DigestOptions(grow_ratio=g) for g in (0.8, 0.95)]
    configs += [DigestOptions(n_features=m, n_dims=k, n_cells=c) for m, k, c in
                ((256, 24, 1), (256, 24, 64), (50, 32, 8), (100, 16, 16), (200, 8, 16), (128, 16, 16), (100, 32, 16),
                 (400, 8, 16))]
    print("\n M   K   c  ratio space        L      build ms match ms  related scores (by baseline)        "
          "unrelated max  correct")
    for opt in configs:
        space = opt.descriptor_space
        pos, neg, t_build, t_match, correct = [], [], [], [], []
        for related, _, p, f0, f1 in images:
            t0 = time.perf_counter()
            d = build_digest(f0, opt)
            t_build.append(time.perf_counter() - t0)
            d = wire.decode(wire.encode(d))
            t0 = time.perf_counter()
            r = match_digest(d, f1, opt)
            t_match.append(time.perf_counter() - t0)
            (pos if related else neg).append(r.score)
            if related and r.score:
                err = np.linalg.norm(p.true_xy1(r.xy_sender_px) - r.xy_receiver_px, axis=1)
                correct.append(np.mean(err < 2.0))
        print(f"{opt.n_features:3d} {opt.n_dims:3d} {opt.n_cells:3d}  {opt.ratio:.2f}  {space:11s} "
              f"{digest_length_bytes(opt.n_features, opt.n_dims):6d}  {1e3 * np.median(t_build):6.1f}   "
              f"{1e3 * np.median(t_match):6.1f}   {' '.join(f'{s:4d}' for s in pos):34s}  {max(neg):4d}   "
              f"{np.mean(correct) if correct else float('nan'):.3f}  grow {opt.grow_ratio}")

    # the selection's strength: the gradient matrix's (default) against SIFT's DoG response, same images
    opt = DigestOptions(strength="response")
    pos, neg = [], []
    for related, _, p, _, f1 in images:
        r = match_digest(build_digest(extract_features(p.image0, strength="response"), opt), f1, opt)
        (pos if related else neg).append(r.score)
    print(f"strength=response (M, K, c defaults): related {' '.join(f'{s:4d}' for s in pos)}, unrelated max {max(neg)}")


if __name__ == "__main__":
    main()
