"""The distributed vision-graph calibration against the central feature solve on textured scenes (issue 21's
must-show figures): for each scene kind and seed, `camnet.sim.graph.run_graph` (digests, clusters, belief
propagation on the simulated radio, and the central solve on the same images), then one table.

    PYTHONPATH=. python tests/bench/bench_feature_calibration.py [--views 20] [--seeds 0 1] [--kinds building room
    courtyard] [--json out.json]

Prints per run: the vision graph (P_d, P_fa), clusters, mean reprojection distributed / central (the paper: 0.59 /
0.34 px; the issue's goal ≤ 1.3×), the own-cluster camera errors after a 7-dof alignment to the truth (distributed
after BP, central), the consistency factors before / after BP (the paper: centre 6×, rotation 2×, focal 1.5×),
bits per node by kind, and run times (distributed initialisation serial and slowest node, BP, central solve).

Then the consistency table: per run, over the cameras estimated by ≥ 2 linked clusters that the central solve
registered, the RMS spread of the clusters' estimates of a camera before and after BP (centre m, rotation °, focal
px; `camnet.sim.graph._against_central`) and the central solve's σ of the same cameras in the scoring's gauge
(`camnet.calib.feature_solve.aligned_covariance`), with the reduction before ÷ after beside the paper's.
"""

from __future__ import annotations

import argparse
import json
import time

from camnet.sim.graph import run_graph


def consistency_row(kind: str, seed: int, s: dict) -> list:
    """One row of the consistency table from a run's summary."""
    d = s["distributed"]
    cons = d.get("consistency", {})
    if "error" in s.get("central", {}) or "central" not in s:
        return [kind, seed, "central solve failed"]
    if not cons:
        return [kind, seed, f"{d['clusters']} cluster(s), no 2 linked by 2 shared cameras"]
    ac = cons.get("against_central", {"error": cons.get("error")})
    if "error" in ac:
        return [kind, seed, ac["error"]]
    b, af, cs = ac["before"], ac["after"], ac["central_sigma"]
    row = [kind, seed, str(cons["clusters"]), str(len(ac["cameras"]))]
    for key, paper in (("centre_m", 6), ("rotation_deg", 2), ("focal_px", 1.5)):
        red = b[key] / af[key] if af[key] > 0 else float("inf")
        row += [f"{b[key]:.3g} / {af[key]:.3g}", f"{cs[key]:.3g}", f"{red:.1f} ({paper})",
                f"{af[key] / cs[key]:.2g}" if cs[key] > 0 else "-"]
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--views", type=int, default=20)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--kinds", nargs="+", default=["building", "room", "courtyard"])
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    rows, raw, cons_rows = [], [], []
    t0 = time.perf_counter()
    for kind in a.kinds:
        for seed in a.seeds:
            r = run_graph(kind, a.views, seed)
            s = r.summary
            d, c, vg = s["distributed"], s.get("central", {}), s["vision_graph"]
            o = d["own_camera_rms"]
            cons = d.get("consistency", {})
            red = cons.get("reduction", {}) if "error" not in cons else {}
            bits = s["bits_sent_per_node"]
            rows.append([
                kind, seed, f"{vg['p_d']:.2f}/{vg['p_fa']:.3f}", f"{d['clusters']}/{a.views}",
                f"{d['mean_reprojection_px']:.3f}", f"{c.get('mean_reprojection_px', float('nan')):.3f}",
                f"{c.get('distributed_over_central_reprojection', float('nan')):.2f}",
                f"{o['centre_m']:.2f}/{o['centre_m_before_bp']:.2f}", f"{c.get('centre_m', float('nan')):.2f}",
                f"{o['rotation_deg']:.2f}/{o['rotation_deg_before_bp']:.2f}",
                f"{c.get('rotation_deg', float('nan')):.2f}",
                f"{o['focal_pct']:.1f}/{o['focal_pct_before_bp']:.1f}", f"{c.get('focal_pct', float('nan')):.1f}",
                f"{c.get('registered', 0)}",
                "/".join(f"{red.get(k, float('nan')):.1f}" for k in ("centre", "rotation", "focal")),
                "/".join(f"{bits[k]['mean'] / 8e3:.1f}" for k in ("digest", "matches", "estimates", "bp")),
                f"{d['time_s']['init_total']:.1f}/{d['time_s']['init_max']:.1f}", f"{d['time_s']['bp_total']:.1f}",
                f"{c.get('time_s', {}).get('solve', float('nan')):.1f}",
            ])
            raw.append({"kind": kind, "seed": seed, "summary": s})
            cons_rows.append(consistency_row(kind, seed, s))
            print(f"{kind} seed {seed} done ({time.perf_counter() - t0:.0f} s)", flush=True)
    head = ["kind", "seed", "Pd/Pfa", "clusters", "reproj dist px", "reproj cent px", "ratio",
            "centre m dist (after/before BP)", "centre m cent", "rot deg dist", "rot deg cent", "focal % dist",
            "focal % cent", "cent reg", "BP spread ÷ c/r/f", "kB/node dig/mat/est/bp", "init s serial/max",
            "BP s", "central solve s"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(str(x) for x in r) + " |")
    head = ["kind", "seed", "linked clusters", "cameras", "centre m spread before / after BP", "centre m central σ",
            "centre ÷ (paper)", "centre after ÷ σ", "rotation ° before / after", "rotation ° central σ",
            "rotation ÷ (paper)", "rotation after ÷ σ", "focal px before / after", "focal px central σ",
            "focal ÷ (paper)", "focal after ÷ σ"]
    print()
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in cons_rows:
        print("| " + " | ".join(str(x) for x in r) + " |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(raw, f, indent=1, default=str)


if __name__ == "__main__":
    main()
