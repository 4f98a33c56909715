"""`camnet sim graph`: the distributed vision-graph calibration (camnet/vision/graph_brain.py) on the simulated
radio (camnet/transport/memory.py: range, latency, jitter, bits by kind), on a textured scene
(camnet/world/textured.py), beside the central feature solve (camnet/calib/feature_solve.py) on the same images,
scored against the scene's truth.

The run: every node takes its image at t = 0, the brains exchange digests, matches, estimates and belief messages
through the radio, in windows of one tick (each window delivers everything due by its end, in arrival order, then
ticks every node). The simulator times each event's handling (wall clock, one core) and books it to the phase the
brain is in after it (digest: features, digest and matching; cluster: tracks and the cluster solve; bp: belief
propagation), so the distributed figures are a serial simulation's, as the paper's are; the parallel figure is the
slowest node's.

Camera model: each camera's principal point and distortion are known (calibrated before deployment, as the paper
assumes) and its focal length is unknown, starting from a `fov_deg` guess; the central solve gets the same.

Scores (`GraphReport`): the vision graph against the scene's true graph (P_d, P_fa; an edge is found when either
end decided it); bits per node by kind; per camera, its own cluster's estimate of it after a 7-dof alignment of
that cluster to the truth (centre m, rotation deg, focal %), before and after BP; the RMS over every (cluster,
camera) estimate (bp.compare_to_reference); the paper's consistency (spread of the clusters' estimates of a
camera) before and after BP, over the largest set of clusters linked by ≥ 2 shared cameras, and beside it the
central solve's 1-σ of the same cameras (its covariance in the scoring's gauge, `aligned_covariance`); mean
reprojection errors; run times.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from camnet.brain import MessageReceived, NeighbourUp, Tick
from camnet.calib.features import CameraPrior
from camnet.errors import CamnetError
from camnet.geometry import so3
from camnet.transport.memory import MemoryTransport, RadioConfig, SimRadio
from camnet.vision import bp
from camnet.vision.graph_brain import GraphBrain, GraphConfig, SceneImage

KINDS = ("digest", "matches", "estimates", "bp")


@dataclass
class GraphReport:
    summary: dict
    per_camera: dict[int, dict]
    per_node_bits: dict[int, dict]
    brains: dict[int, GraphBrain] = field(repr=False, default_factory=dict)
    central: object = field(repr=False, default=None)


def truth_theta(scene) -> dict[int, np.ndarray]:
    """camera → θ = (ω of R_cam_world, centre, f) of the scene's truth."""
    out = {}
    for k, v in enumerate(scene.views):
        T = v.T_world_cam
        out[k] = np.r_[so3.log(T[:3, :3].T), T[:3, 3], v.camera.fx]
    return out


def _errors(cameras: tuple[int, ...], theta: np.ndarray, truth: dict[int, np.ndarray]) -> dict[int, tuple]:
    """Per camera (centre m, rotation deg, focal %) after a 7-dof alignment of `theta` to the truth."""
    ref = np.stack([truth[c] for c in cameras])
    g = bp.align_similarity(theta, ref)
    th = g.apply_theta(theta)
    out = {}
    for k, c in enumerate(cameras):
        dr = np.degrees(np.linalg.norm(so3.log(so3.exp(th[k, :3]) @ so3.exp(ref[k, :3]).T)))
        out[c] = (float(np.linalg.norm(th[k, 3:6] - ref[k, 3:6])), float(dr),
                  float(100.0 * abs(th[k, 6] / ref[k, 6] - 1.0)))
    return out


def _rms(v) -> float:
    v = np.asarray(list(v), dtype=float)
    return float(np.sqrt(np.mean(v**2))) if len(v) else math.nan


def priors_for(scene, fov_deg: float) -> list[CameraPrior]:
    """Unknown focal lengths from a field-of-view guess; principal point and distortion as calibrated."""
    return [CameraPrior.from_fov(v.camera.width, v.camera.height, fov_deg,
                                 principal_point_px=(v.camera.cx, v.camera.cy), dist=tuple(v.camera.dist))
            for v in scene.views]


def run_graph(kind: str, views: int, seed: int, *, width: int = 640, height: int = 480, range_m: float | None = None,
              config: GraphConfig | None = None, fov_deg: float = 60.0, central: bool = True,
              max_time_s: float = 30.0, progress=None, noise_seed: int | None = None) -> GraphReport:
    """The run on scene (kind, views, seed); `noise_seed` draws the images' sensor noise (default: the scene
    seed; `mock://scene`'s frame at t s is the draw round(1000 t))."""
    from camnet.calib.feature_solve import solve_images
    from camnet.world.textured import make_scene, render_view, true_vision_graph

    cfg = config or GraphConfig(fov_deg=fov_deg)
    wall0 = time.perf_counter()
    scene = make_scene(kind, views, seed, width=width, height=height)
    images = [render_view(scene, i, seed=seed if noise_seed is None else noise_seed) for i in range(views)]
    t_scene = time.perf_counter() - wall0
    say = progress or (lambda _m: None)
    say(f"scene {kind} ({views} views, {width}x{height}) in {t_scene:.1f} s")
    pos = {i: v.T_world_cam[:3, 3] for i, v in enumerate(scene.views)}
    span = float(max(np.linalg.norm(pos[a] - pos[b]) for a in pos for b in pos))
    radio_cfg = RadioConfig(range_m=range_m if range_m is not None else span + 1.0)
    radio = SimRadio(pos, radio_cfg, np.random.default_rng([seed, 8]))
    priors = priors_for(scene, fov_deg)
    brains = {i: GraphBrain(i, priors[i], cfg) for i in range(views)}
    trs = {i: MemoryTransport(i, radio.neighbours(i)) for i in range(views)}
    for i, tr in trs.items():
        tr.set_interest(brains[i].wants)
    phase_s = {i: {"digest": 0.0, "cluster": 0.0, "bp": 0.0} for i in range(views)}

    def drive(i: int, ev) -> None:
        b, tr = brains[i], trs[i]
        tr.set_time(ev.t_s)
        before = b.phase
        t = time.perf_counter()
        outs = b.handle(ev)
        dt = time.perf_counter() - t
        ph = b.phase if b.phase in phase_s[i] else before
        if ph in phase_s[i]:
            phase_s[i][ph] += dt
        for o in outs:
            if hasattr(o, "channel"):
                radio.broadcast(i, o.payload, ev.t_s, o.kind, o.channel)
            else:
                radio.unicast(i, o.dst, o.payload, ev.t_s, o.kind)
        del tr

    for i in range(views):
        for k in radio.neighbours(i):
            drive(i, NeighbourUp(0.0, k))
    for i in range(views):
        drive(i, SceneImage(0.0, images[i]))
    tick = min(b.tick_s for b in brains.values())
    t = 0.0
    while t <= max_time_s:
        t += tick
        while (nxt := radio.next_arrival_s()) is not None and nxt <= t:
            for d in radio.due_until(nxt):
                ok = trs[d.dst].deliver(d.src, d.payload, d.t_rx_s, d.channel)
                radio.heard(d, ok)
                for r in trs[d.dst].receive():
                    drive(d.dst, MessageReceived(r.t_rx_s, r.src, r.payload))
        for i in range(views):
            drive(i, Tick(t))
        if all(b.phase == "done" for b in brains.values()) and radio.pending() == 0:
            break
    t_sim = t
    say(f"distributed run: {t_sim:.2f} s simulated, {time.perf_counter() - wall0 - t_scene:.1f} s wall")

    # -- the vision graph ---------------------------------------------------------------------------------------
    true_e = {tuple(sorted(e)) for e in true_vision_graph(scene)}
    found = {tuple(sorted((i, j))) for i, b in brains.items() for j in b.edges_decided()}
    n_pairs = views * (views - 1) // 2
    in_range = {(a, b) for a in range(views) for b in radio.neighbours(a) if a < b}
    summary: dict = {
        "scene": {"kind": kind, "views": views, "seed": seed, "width": width, "height": height},
        "radio": {"range_m": radio_cfg.range_m, "pairs_in_range": len(in_range), "pairs": n_pairs},
        "vision_graph": {
            "true_edges": len(true_e), "found_edges": len(found), "correct": len(found & true_e),
            "p_d": len(found & true_e) / max(len(true_e), 1),
            "p_fa": len(found - true_e) / max(n_pairs - len(true_e), 1),
            "p_d_in_range": len(found & true_e & in_range) / max(len(true_e & in_range), 1),
        },
        "simulated_s": t_sim,
    }
    # -- bits ------------------------------------------------------------------------------------------------
    per_node_bits = {i: {k: int(radio.stats[i].by_kind_bits_sent.get(k, 0)) for k in KINDS} for i in range(views)}
    for i in range(views):
        per_node_bits[i]["received"] = int(radio.stats[i].bits_received)
    summary["bits_sent_per_node"] = {k: {"mean": float(np.mean([per_node_bits[i][k] for i in range(views)])),
                                         "max": int(max(per_node_bits[i][k] for i in range(views)))}
                                     for k in (*KINDS, "received")}
    # -- estimates ---------------------------------------------------------------------------------------------
    truth = truth_theta(scene)
    initial = {i: b.initial for i, b in brains.items() if b.initial is not None}
    refined = {i: b.estimate() for i, b in brains.items() if b.initial is not None}
    covered = sorted({c for e in initial.values() for c in e.cameras})
    per_camera: dict[int, dict] = {}
    for i, e in initial.items():
        e0 = _errors(e.cameras, e.theta, truth)[i]
        e1 = _errors(refined[i].cameras, refined[i].theta, truth)[i]
        per_camera[i] = {"cluster": list(e.cameras), "centre_m": e1[0], "rotation_deg": e1[1], "focal_pct": e1[2],
                         "centre_m_before_bp": e0[0], "rotation_deg_before_bp": e0[1], "focal_pct_before_bp": e0[2],
                         "mean_px": brains[i].mean_px, "bp_rounds": brains[i].bp_round}
    mean_px = [brains[i].mean_px for i in initial if brains[i].mean_px is not None]
    dist: dict = {
        "clusters": len(initial), "cameras_in_a_cluster": len(covered), "cameras_own_cluster": len(initial),
        "mean_reprojection_px": float(np.mean(mean_px)) if mean_px else math.nan,
        "own_camera_rms": {
            "centre_m": _rms(p["centre_m"] for p in per_camera.values()),
            "rotation_deg": _rms(p["rotation_deg"] for p in per_camera.values()),
            "focal_pct": _rms(p["focal_pct"] for p in per_camera.values()),
            "centre_m_before_bp": _rms(p["centre_m_before_bp"] for p in per_camera.values()),
            "rotation_deg_before_bp": _rms(p["rotation_deg_before_bp"] for p in per_camera.values()),
            "focal_pct_before_bp": _rms(p["focal_pct_before_bp"] for p in per_camera.values()),
        },
        "counters": _sum_counters(brains),
    }
    comp = _largest_overlap_component(initial)
    spreads = None
    if len(comp) >= 2:
        try:
            c0 = bp.consistency({o: initial[o] for o in comp})
            c1 = bp.consistency({o: refined[o] for o in comp})
            spreads = (c0, c1)
            red = bp.spread_reduction(c0, c1)
            dist["consistency"] = {
                "clusters": len(comp),
                "before": {"centre_rel": c0.centre_rel, "rotation_deg": math.degrees(c0.rotation_rad),
                           "focal_px": c0.focal_px},
                "after": {"centre_rel": c1.centre_rel, "rotation_deg": math.degrees(c1.rotation_rad),
                          "focal_px": c1.focal_px},
                "reduction": {"centre": red[0], "rotation": red[1], "focal": red[2]},
            }
        except CamnetError as e:
            dist["consistency"] = {"error": str(e)}
    # -- run times -------------------------------------------------------------------------------------------------
    init_s = [brains[i].status().cluster_solve_s or 0.0 for i in initial]
    dist["time_s"] = {
        "digest_total": float(sum(p["digest"] for p in phase_s.values())),
        "init_total": float(sum(init_s)), "init_max": float(max(init_s, default=0.0)),
        "cluster_phase_total": float(sum(p["cluster"] for p in phase_s.values())),
        "bp_total": float(sum(p["bp"] for p in phase_s.values())),
        "bp_max": float(max((p["bp"] for p in phase_s.values()), default=0.0)),
    }
    summary["distributed"] = dist
    # -- the central baseline ----------------------------------------------------------------------------------
    cres = None
    if central:
        t0 = time.perf_counter()
        try:
            cres = solve_images(images, priors, features=[b.features for b in brains.values()])
        except CamnetError as e:
            summary["central"] = {"error": str(e)}
        else:
            sol = cres.solution
            th = sol.theta()
            cams = tuple(sorted(th))
            errs = _errors(cams, np.stack([th[c] for c in cams]), truth)
            for c in cams:
                per_camera.setdefault(c, {})
                per_camera[c].update(central_centre_m=errs[c][0], central_rotation_deg=errs[c][1],
                                     central_focal_pct=errs[c][2])
            try:
                sig = _central_sigma(sol, truth)
            except CamnetError as e:  # a covariance not determined: the scores stand without it
                sig = {}
                say(f"central covariance: {e}")
            for c, v in sig.items():
                per_camera[c].update(central_sigma_centre_m=v[0], central_sigma_rotation_deg=v[1],
                                     central_sigma_focal_px=v[2])
            summary["central"] = {
                "registered": len(cams), "mean_reprojection_px": sol.mean_px, "rms_reprojection_px": sol.rms_px,
                "sigma_px": sol.sigma_px,
                "sigma_rms": {"centre_m": _rms(v[0] for v in sig.values()),
                              "rotation_deg": _rms(v[1] for v in sig.values()),
                              "focal_px": _rms(v[2] for v in sig.values())},
                "centre_m": _rms(e[0] for e in errs.values()), "rotation_deg": _rms(e[1] for e in errs.values()),
                "focal_pct": _rms(e[2] for e in errs.values()),
                "time_s": {k: cres.timings_s[k] for k in ("matching", "solve", "solve_register", "solve_adjust")},
                "pairs_matched": len(cres.pairs), "points": len(sol.point_ids),
            }
            say(f"central solve in {time.perf_counter() - t0:.1f} s")
        if "error" not in summary["central"]:
            c = summary["central"]
            dm = dist["mean_reprojection_px"]
            c["distributed_over_central_reprojection"] = dm / c["mean_reprojection_px"]
            c_init = c["time_s"]["solve"]
            dist["time_s"]["central_solve_over_init_total"] = c_init / max(dist["time_s"]["init_total"], 1e-9)
            if spreads is not None:
                dist["consistency"]["against_central"] = _against_central(spreads, per_camera, truth)
    summary["wall_s"] = time.perf_counter() - wall0
    return GraphReport(summary, per_camera, per_node_bits, brains, cres)


def _central_sigma(sol, truth: dict[int, np.ndarray]) -> dict[int, tuple[float, float, float]]:
    """Per camera the central solve's 1-σ (centre m, rotation deg, focal px) in the scoring's gauge (a 7-dof
    similarity fit over its registered cameras, `aligned_covariance`), lengths in metres by the ratio of the true to
    the estimated scene scale over those cameras."""
    from camnet.calib.feature_solve import aligned_covariance, network_covariance

    ks = sorted(sol.T_world_cam)
    T_ref = {c: np.linalg.inv(sol.T_world_cam[ks[0]]) @ T for c, T in sol.T_world_cam.items()}
    acov = aligned_covariance(network_covariance(sol, ks[0], (ks[0], ks[1])), T_ref)
    m_per_unit = bp.scene_scale(np.stack([truth[c] for c in ks])) / bp.scene_scale(
        np.stack([np.r_[np.zeros(3), T_ref[c][:3, 3], 0.0] for c in ks]))
    out = {}
    for c in ks:
        sg = acov.sigma(c)
        out[c] = (sg["centre"] * m_per_unit, sg["rotation_deg"], sg.get("f_px", 0.0))
    return out


def _against_central(spreads, per_camera: dict[int, dict], truth: dict[int, np.ndarray]) -> dict:
    """The clusters' spread of each camera before and after BP beside the central solve's σ of it, over the
    cameras estimated by ≥ 2 clusters that the central solve registered: RMS over them of each, centres in metres
    (the common frame's unit times the true over the common frame's scene scale)."""
    c0, c1 = spreads
    cams = sorted(c for c in c0.per_camera if "central_sigma_centre_m" in per_camera.get(c, {}))
    if not cams:
        return {"error": "no camera estimated by two clusters is registered by the central solve"}
    out: dict = {"cameras": cams}
    for name, cons in (("before", c0), ("after", c1)):
        m_per_unit = bp.scene_scale(np.stack([truth[c] for c in sorted(cons.per_camera)])) / cons.scene_scale
        v = np.array([cons.per_camera[c][1:] for c in cams])
        out[name] = {"centre_m": float(np.sqrt(np.mean(v[:, 0] ** 2))) * m_per_unit,
                     "rotation_deg": math.degrees(float(np.sqrt(np.mean(v[:, 1] ** 2)))),
                     "focal_px": float(np.sqrt(np.mean(v[:, 2] ** 2)))}
    out["central_sigma"] = {"centre_m": _rms(per_camera[c]["central_sigma_centre_m"] for c in cams),
                            "rotation_deg": _rms(per_camera[c]["central_sigma_rotation_deg"] for c in cams),
                            "focal_px": _rms(per_camera[c]["central_sigma_focal_px"] for c in cams)}
    return out


def _largest_overlap_component(ests: dict) -> list[int]:
    """The owners of the largest set of clusters linked by sharing ≥ 2 cameras (where one common frame exists:
    the consistency metric needs it)."""
    owners = sorted(ests)
    seen: set[int] = set()
    best: list[int] = []
    for o in owners:
        if o in seen:
            continue
        comp, todo = [], [o]
        seen.add(o)
        while todo:
            a = todo.pop()
            comp.append(a)
            for b in owners:
                if b not in seen and len(set(ests[a].cameras) & set(ests[b].cameras)) >= 2:
                    seen.add(b)
                    todo.append(b)
        if len(comp) > len(best):
            best = sorted(comp)
    return best


def _sum_counters(brains) -> dict[str, int]:
    out: dict[str, int] = {}
    for b in brains.values():
        for k, v in b.counters.items():
            out[k] = out.get(k, 0) + v
    return out


def format_report(r: GraphReport) -> str:
    s = r.summary
    vg, d = s["vision_graph"], s["distributed"]
    lines = [
        f"scene {s['scene']['kind']} {s['scene']['views']} views seed {s['scene']['seed']} "
        f"({s['scene']['width']}x{s['scene']['height']}), radio range {s['radio']['range_m']:.0f} m "
        f"({s['radio']['pairs_in_range']}/{s['radio']['pairs']} pairs in range)",
        f"vision graph: {vg['found_edges']} edges found, {vg['correct']} of {vg['true_edges']} true: "
        f"P_d {vg['p_d']:.2f} (in range {vg['p_d_in_range']:.2f}), P_fa {vg['p_fa']:.3f}",
        "bits sent per node (mean / max): " + ", ".join(
            f"{k} {v['mean'] / 8e3:.1f} / {v['max'] / 8e3:.1f} kB" for k, v in s["bits_sent_per_node"].items()),
        f"clusters: {d['clusters']} (cameras in a cluster {d['cameras_in_a_cluster']}/{s['scene']['views']}); "
        f"counters {d['counters']}",
    ]
    o = d["own_camera_rms"]
    lines.append(f"distributed (own cluster, 7-dof to truth), RMS: centre {o['centre_m']:.3f} m "
                 f"(before BP {o['centre_m_before_bp']:.3f}), rotation {o['rotation_deg']:.2f}° "
                 f"({o['rotation_deg_before_bp']:.2f}), focal {o['focal_pct']:.2f} % ({o['focal_pct_before_bp']:.2f})")
    c = s.get("central")
    if c and "error" not in c:
        lines.append(f"central: {c['registered']} cameras, centre {c['centre_m']:.3f} m, rotation "
                     f"{c['rotation_deg']:.2f}°, focal {c['focal_pct']:.2f} %")
        lines.append(f"mean reprojection: distributed {d['mean_reprojection_px']:.3f} px, central "
                     f"{c['mean_reprojection_px']:.3f} px (ratio {c['distributed_over_central_reprojection']:.2f})")
    elif c:
        lines.append(f"central: {c['error']}")
    cons = d.get("consistency")
    if cons and "error" not in cons:
        b, a, red = cons["before"], cons["after"], cons["reduction"]
        lines.append(f"consistency ({cons['clusters']} linked clusters) before → after BP: centre "
                     f"{b['centre_rel']:.4f} → {a['centre_rel']:.4f} "
                     f"(×{red['centre']:.1f}), rotation {b['rotation_deg']:.3f}° → {a['rotation_deg']:.3f}° "
                     f"(×{red['rotation']:.1f}), focal {b['focal_px']:.2f} → {a['focal_px']:.2f} px "
                     f"(×{red['focal']:.1f})")
        ac = cons.get("against_central")
        if ac and "error" not in ac:
            b, a, cs = ac["before"], ac["after"], ac["central_sigma"]
            lines.append(f"spread of the {len(ac['cameras'])} cameras the central solve registered, before → after "
                         f"BP, and the central σ: centre {b['centre_m']:.3f} → {a['centre_m']:.3f} m (σ "
                         f"{cs['centre_m']:.3f}), rotation {b['rotation_deg']:.3f}° → {a['rotation_deg']:.3f}° (σ "
                         f"{cs['rotation_deg']:.3f}°), focal {b['focal_px']:.2f} → {a['focal_px']:.2f} px (σ "
                         f"{cs['focal_px']:.2f})")
    ts = d["time_s"]
    line = (f"time: distributed init {ts['init_total']:.2f} s serial ({ts['init_max']:.2f} s slowest node), "
            f"BP {ts['bp_total']:.2f} s serial")
    if c and "error" not in c:
        line += (f"; central matching {c['time_s']['matching']:.2f} s, solve {c['time_s']['solve']:.2f} s "
                 f"(×{ts['central_solve_over_init_total']:.1f} the distributed init)")
    lines.append(line)
    return "\n".join(lines)


__all__ = ["GraphReport", "format_report", "priors_for", "run_graph", "truth_theta"]
