"""The daemon test's scene in the simulator over noise draws (docs/vision_graph.md, "The daemon", "Measured"):
`camnet.sim.graph.run_graph` on `building` seed 2, 6 views, with the images' sensor noise drawn by each seed given.
The draw 6000 is the image `tests/daemon/test_daemon_graph.py`'s daemons take (mock://scene's frame at 6 s).

    OMP_NUM_THREADS=1 PYTHONPATH=. python tests/bench/bench_graph_daemon_scene.py [--size 480 360]
        [--noise-seeds 1000 1001 1002 6000]

Prints per draw: the vision graph (P_d, P_fa), the clusters solved and the counters, and per cluster its own
camera's errors after a 7-dof alignment to the truth (centre m, rotation deg, focal %), before and after BP.
"""

from __future__ import annotations

import argparse
import time

from camnet.sim.graph import run_graph


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, nargs=2, default=[480, 360])
    ap.add_argument("--noise-seeds", type=int, nargs="+", default=[1000, 1001, 1002, 6000])
    a = ap.parse_args()
    w, h = a.size
    for ns in a.noise_seeds:
        t0 = time.perf_counter()
        r = run_graph("building", 6, 2, width=w, height=h, central=False, noise_seed=ns)
        vg, d = r.summary["vision_graph"], r.summary["distributed"]
        print(f"{w}x{h} noise {ns}: P_d {vg['p_d']:.2f} P_fa {vg['p_fa']:.2f}, clusters {d['clusters']}, counters "
              f"{d['counters']}, {time.perf_counter() - t0:.1f} s", flush=True)
        for c, p in sorted(r.per_camera.items()):
            print(f"    camera {c}: cluster of {len(p['cluster'])}, after BP {p['centre_m']:.3f} m "
                  f"{p['rotation_deg']:.2f} deg {p['focal_pct']:.1f} %, before {p['centre_m_before_bp']:.3f} m "
                  f"{p['rotation_deg_before_bp']:.2f} deg {p['focal_pct_before_bp']:.1f} % ({p['bp_rounds']} rounds)",
                  flush=True)


if __name__ == "__main__":
    main()
