"""Benchmark: the textured test world (camnet/world/textured.py) — scene and vision-graph sizes, render times, and
how the true vision graph compares with what full SIFT matching finds.

1. Per kind and view count: time to make the scene (geometry, cameras, vision graph and its connectivity repair),
   the true vision graph (nodes, edges, degree range) and the share of pairs whose "alike" overlap is zero, weak
   (< MIN_OVERLAP) or strong (≥ 0.3).
2. Render time per 640 × 480 view: the first render of a view (drawing the textures it sees and its camera's
   distortion map) and again (textures and map cached).
3. With --sift: every pair of a 20-view scene matched with all SIFT features (ratio 0.75, one match per feature of
   the second image), a match correct when within 3 px of the true correspondence; the share of true edges with
   ≥ 20 correct matches, of non-edges with ≥ 20, and the largest number of correct matches in a pair with zero
   alike overlap.

Run: .venv/bin/python tests/bench/bench_textured_scenes.py [--sift]
"""

from __future__ import annotations

import statistics
import sys
import time

import cv2
import numpy as np

from camnet.world import textured as tw


def graphs(counts=(24, 40, 60)) -> None:
    print(f"{'kind':10s} {'views':>5s} {'make s':>7s}  graph{'':43s} {'zero':>5s} {'weak':>5s} {'strong':>6s}")
    for kind in tw.KINDS:
        for n in counts:
            t0 = time.perf_counter()
            scene = tw.make_scene(kind, n, 0)
            dt = time.perf_counter() - t0
            ov = tw.view_overlap(scene)
            S = np.minimum(ov, ov.T)[np.triu_indices(n, 1)]
            print(f"{kind:10s} {n:5d} {dt:7.2f}  {tw.graph_summary(n, tw.true_vision_graph(scene)):48s} "
                  f"{np.mean(S == 0):5.2f} {np.mean((S > 0) & (S < tw.MIN_OVERLAP)):5.2f} {np.mean(S >= 0.3):6.2f}")


def renders(n_views: int = 24, n_timed: int = 6) -> None:
    print(f"\nrender time per 640×480 view ({n_timed} views of a {n_views}-view scene), median [min, max]")
    for kind in tw.KINDS:
        scene = tw.make_scene(kind, n_views, 0)
        first, again = [], []
        for i in range(n_timed):
            t0 = time.perf_counter()
            tw.render_view(scene, i)
            first.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            tw.render_view(scene, i)
            again.append(time.perf_counter() - t0)
        print(f"{kind:10s} first {statistics.median(first):.3f} s [{min(first):.3f}, {max(first):.3f}]   "
              f"cached {statistics.median(again):.3f} s [{min(again):.3f}, {max(again):.3f}]")


def sift_agreement(n: int = 20) -> None:
    print(f"\nfull SIFT on every pair of a {n}-view scene against the true vision graph")
    sift = cv2.SIFT_create()
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    for kind in tw.KINDS:
        scene = tw.make_scene(kind, n, 0)
        feats = []
        for i in range(n):
            kp, des = sift.detectAndCompute(tw.render_view(scene, i), None)
            feats.append((np.array([k.pt for k in kp]), des))
        edges = tw.true_vision_graph(scene)
        ov = tw.view_overlap(scene)
        correct = {}
        for a in range(n):
            for b in range(a + 1, n):
                good = {}
                for m in matcher.knnMatch(feats[a][1], feats[b][1], k=2):
                    ratio_ok = len(m) == 2 and m[0].distance < 0.75 * m[1].distance
                    if ratio_ok and (m[0].trainIdx not in good or m[0].distance < good[m[0].trainIdx].distance):
                        good[m[0].trainIdx] = m[0]
                ua = feats[a][0][[m.queryIdx for m in good.values()]].reshape(-1, 2)
                ub = feats[b][0][[m.trainIdx for m in good.values()]].reshape(-1, 2)
                X, plane = tw.backproject(scene, a, ua)
                hit = plane >= 0
                ok = np.zeros(len(ua), bool)
                if hit.any():
                    ok[hit] = tw.visible(scene, b, X[hit]) & (
                        np.linalg.norm(tw.project(scene, b, X[hit]) - ub[hit], axis=1) < 3.0)
                correct[(a, b)] = int(ok.sum())
        on = [c for p, c in correct.items() if p in edges]
        off = [c for p, c in correct.items() if p not in edges]
        zero = [c for (a, b), c in correct.items() if ov[a, b] == 0 and ov[b, a] == 0]
        print(f"{kind:10s} edges {len(on):3d}: ≥20 correct {np.mean(np.array(on) >= 20):.2f} | non-edges "
              f"{len(off):3d}: ≥20 correct {np.mean(np.array(off) >= 20):.2f} | zero-overlap pairs {len(zero):3d}: "
              f"most correct {max(zero) if zero else 0}")


if __name__ == "__main__":
    graphs()
    renders()
    if "--sift" in sys.argv:
        sift_agreement()
