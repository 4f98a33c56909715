"""Where a simulated online calibration's error comes from: every edge and every pose against the ground truth.

After a run with the nodes in this process (`RunOptions.workers = 1`), `diagnose` reads each online node's edge
table and pose (p2p and cluster nodes; the baselines have neither) and compares them with the truth:

* each fused edge T_cam_i_cam_k (reported once, by the lower id) with its squared Mahalanobis distance from the
  true edge under its own covariance: a wrong edge is one the node is sure of and should not be;
* each pose in its node's own reference frame (the true T_world_cam of the reference taken as the world), its
  source (pose graph, resection, factors), and the pose-graph candidates it has now: per neighbour with an edge,
  the neighbour's pose as heard, the edge, and the candidate T_world_k T_cam_k_cam_i they give. A node whose
  candidates agree with each other but not with the truth holds an error its neighbours share; one whose
  candidates disagree has a wrong input.

`scripts/trace_poses.py` runs a scenario and prints the report.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from camnet.errors import InputError
from camnet.geometry import se3
from camnet.node import fusion
from camnet.node.online import OnlineNode


@dataclass
class EdgeError:
    i: int
    k: int
    part: str  # "adjusted" (the neighbourhood adjustment), "own" (a two-view fit), "peer" (the other end's)
    mahalanobis2: float
    translation_m: float
    rotation_deg: float
    n_frames: int


@dataclass
class CandidateError:
    k: int
    reference: int
    hops: int
    heard_translation_m: float  # the neighbour's pose as this node heard it, in its reference
    heard_rotation_deg: float
    edge_translation_m: float
    edge_rotation_deg: float
    translation_m: float  # the candidate pose of this node it gives
    rotation_deg: float


@dataclass
class PoseError:
    i: int
    reference: int
    hops: int
    source: str
    translation_m: float
    rotation_deg: float
    sigma_m: float  # sqrt of the trace of the reported position covariance
    candidates: list[CandidateError] = field(default_factory=list)


@dataclass
class Diagnosis:
    edges: list[EdgeError]  # worst first (by Mahalanobis distance)
    poses: list[PoseError]  # worst first (by translation error); references left out


def _error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Position (m) and rotation (°) error of T_est (a camera pose or an edge) against T_true."""
    dt_m, dr_rad = se3.distance(T_est, T_true)
    return dt_m, float(np.degrees(dr_rad))


def diagnose(nodes: dict, T_world_true: dict[int, np.ndarray]) -> Diagnosis:
    """`nodes` by index (`RunResult.nodes`), `T_world_true` each camera's true pose by the same index."""
    online = {i: n for i, n in nodes.items() if isinstance(n, OnlineNode)}
    if not online:
        raise InputError("no online node to diagnose: run p2p or cluster with workers = 1", where="--approach")

    def rel(ref: int, i: int) -> np.ndarray:
        return se3.inverse(T_world_true[ref]) @ T_world_true[i]

    edges = []
    for i, n in sorted(online.items()):
        st = n.edges.state
        for k in n.edges:
            if k < i and k in online:
                continue  # reported by the lower id
            e = n.edges.get(k)
            T_true = rel(i, k)
            part = "adjusted" if k in st.adjusted else ("own" if k in st.own else "peer")
            dt, dr = _error(e.T_i_k, T_true)
            edges.append(EdgeError(i, k, part, fusion.mahalanobis2(e.T_i_k, T_true, e.cov), dt, dr,
                                   int(e.n_frames)))
    edges.sort(key=lambda x: -x.mahalanobis2)

    poses = []
    for i, n in sorted(online.items()):
        ps = n.pose.state
        est = n.pose.estimate()  # the pose as the node reports it
        if est is None or est.reference == i:
            continue
        dt, dr = _error(est.T_world_cam, rel(est.reference, i))
        sigma_m = float(np.sqrt(max(np.trace(est.cov[:3, :3]), 0.0)))
        pe = PoseError(i, est.reference, est.hops, ps.source, dt, dr, sigma_m)
        for k in n.edges:
            g = ps.neighbours.get(k)
            if g is None:
                continue
            e = n.edges.get(k)
            ht, hr = _error(g.T_world, rel(g.reference, k))
            et, er = _error(e.T_i_k, rel(i, k))
            ct, cr = _error(g.T_world @ se3.inverse(e.T_i_k), rel(g.reference, i))
            pe.candidates.append(CandidateError(k, g.reference, g.hops, ht, hr, et, er, ct, cr))
        poses.append(pe)
    poses.sort(key=lambda x: -x.translation_m)
    return Diagnosis(edges, poses)


def report(d: Diagnosis, worst: int = 10, bad_m: float = 0.3) -> str:
    """The diagnosis as text: edge and pose statistics, the worst edges, the worst poses with their candidates."""
    lines = [f"edges: {len(d.edges)}; beyond the 99.9 % gate (χ²₆ > {fusion.CHI2_6DOF_999}): "
             f"{sum(e.mahalanobis2 > fusion.CHI2_6DOF_999 for e in d.edges)}; χ²₆ > 100: "
             f"{sum(e.mahalanobis2 > 100 for e in d.edges)}"]
    for e in d.edges[:worst]:
        lines.append(f"  edge {e.i}-{e.k} {e.part:8s} χ² {e.mahalanobis2:10.1f}  {e.translation_m:.3f} m "
                     f"{e.rotation_deg:.3f}°  {e.n_frames} frames")
    by_source: dict[str, int] = {}
    for p in d.poses:
        if p.translation_m > bad_m:
            by_source[p.source] = by_source.get(p.source, 0) + 1
    lines.append(f"poses: {len(d.poses)}; more than {bad_m} m off in their reference: "
                 f"{sum(by_source.values())} {by_source}")
    for p in d.poses[:worst]:
        lines.append(f"  node {p.i}: reference {p.reference}, {p.hops} hops, {p.source}: {p.translation_m:.2f} m "
                     f"{p.rotation_deg:.2f}° (σ {p.sigma_m:.3f} m)")
        for c in p.candidates:
            lines.append(f"    via {c.k} (reference {c.reference}, {c.hops} hops): heard {c.heard_translation_m:.2f} m "
                         f"{c.heard_rotation_deg:.2f}°, edge {c.edge_translation_m:.3f} m {c.edge_rotation_deg:.3f}° "
                         f"→ candidate {c.translation_m:.2f} m {c.rotation_deg:.2f}°")
    return "\n".join(lines)
