"""Belief propagation over cluster estimates (camnet/vision/bp.py) on the synthetic facade networks of
tests/vision/test_bp.py: consistency spread before and after (the paper's metric), iterations, CPU time, and
accuracy against the exact centralised fusion and ground truth, for the full and diagonal variants; on a tree,
agreement of the full variant with the exact fusion. Prints figures; not a pass/fail test.

    .venv/bin/python tests/bench/bench_bp.py                      # 12 cameras, neighbours within 2
    .venv/bin/python tests/bench/bench_bp.py --cameras 15 --hops 3 --seed 4
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

from camnet.vision import bp

_spec = importlib.util.spec_from_file_location("bp_synthetic", Path(__file__).parents[1] / "vision" / "test_bp.py")
synth = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(synth)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cameras", type=int, default=12)
    ap.add_argument("--hops", type=int, default=2, help="vision-graph neighbours within this many along the facade")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--noise", type=float, default=1.0, help="multiplies the test's noise levels")
    args = ap.parse_args()

    truth, ests = synth.network(args.cameras, args.hops, args.seed, args.noise)
    graph = bp.cluster_graph(ests)
    n_edges = sum(len(v) for v in graph.values()) // 2
    print(f"{args.cameras} cameras, clusters of {min(len(e.cameras) for e in ests)}-"
          f"{max(len(e.cameras) for e in ests)}, {n_edges} cluster-graph edges")
    exact, _ = synth.exact_fusion(ests, truth)
    ref_exact = {k: exact[k] for k in range(len(exact))}
    ref_truth = {k: truth[k] for k in range(len(truth))}
    spread0 = bp.consistency(ests)
    e0, t0 = bp.compare_to_reference(ests, ref_exact), bp.compare_to_reference(ests, ref_truth)
    print(f"before: spread centre {spread0.centre_rel:.2e} (× scene scale), rotation {spread0.rotation_rad:.2e} rad, "
          f"focal {spread0.focal_px:.3f} px; error vs exact fusion centre {e0.centre_rel:.2e}, vs truth "
          f"centre {t0.centre_rel:.2e}, rotation {t0.rotation_rad:.2e} rad, focal {t0.focal_px:.2f} px")
    for variant in bp.VARIANTS:
        c0 = time.process_time()
        run = bp.run_bp_report(ests, variant=variant)
        cpu_s = time.process_time() - c0
        refined = list(run.estimates.values())
        spread1 = bp.consistency(refined)
        fc, fr, ff = bp.spread_reduction(spread0, spread1)
        e1, t1 = bp.compare_to_reference(refined, ref_exact), bp.compare_to_reference(refined, ref_truth)
        print(f"{variant:>8}: {run.iterations} iterations ({'converged' if run.converged else 'NOT converged'}), "
              f"{cpu_s:.2f} s CPU; spread reduced ×{fc:.0f} centre, ×{fr:.0f} rotation, ×{ff:.0f} focal; "
              f"error vs exact fusion centre {e1.centre_rel:.2e}, rotation {e1.rotation_rad:.2e} rad, "
              f"focal {e1.focal_px:.3f} px; vs truth centre {t1.centre_rel:.2e}, rotation {t1.rotation_rad:.2e} "
              f"rad, focal {t1.focal_px:.2f} px")

    truth, ests = synth.network(args.cameras, 1, args.seed, args.noise)
    exact, _ = synth.exact_fusion(ests, truth)
    run = bp.run_bp_report(ests, variant="full", iterations=200, tol=1e-10)
    before, after = synth.deviation(ests, exact), synth.deviation(list(run.estimates.values()), exact)
    print(f"tree (neighbours within 1), full: {run.iterations} iterations to 1e-10; largest deviation from the exact "
          f"fusion / before: centre {after[0] / before[0]:.2e}, rotation {after[1] / before[1]:.2e}, "
          f"focal {after[2] / before[2]:.2e}")


if __name__ == "__main__":
    main()
