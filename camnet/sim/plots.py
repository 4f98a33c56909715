"""The paper's figures from run results: RMSE over time (Figs. 5–6), cameras calibrated (Fig. 7), bits sent,
received per approach (Fig. 8), maximum memory per node (Fig. 9). matplotlib with the Agg backend."""

from __future__ import annotations

import math
from pathlib import Path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _series(result, key: str):
    t = [r["t_s"] for r in result.timeline]
    v = [r.get(key, math.nan) for r in result.timeline]
    return t, v


def write_figures(results: list, out_dir: str | Path) -> list[Path]:
    """One PNG per figure; every approach in `results` side by side."""
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    label = {
        "p2p": "peer-to-peer",
        "faithful": "peer-to-peer (paper as written)",
        "centralized": "centralized",
        "offline": "distributed offline",
        "cluster": "cluster-based",
        "cluster-faithful": "cluster-based (paper as written)",
    }
    for key, ylabel, fname, scale, logy in (
        ("translation_rmse_m", "translation RMSE (m)", "fig5_translation_rmse.png", 1.0, True),
        ("rotation_rmse_deg", "rotation RMSE (deg)", "fig6_rotation_rmse.png", 1.0, True),
        ("cameras_calibrated", "cameras calibrated", "fig7_cameras_calibrated.png", 1.0, False),
    ):
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        for r in results:
            t, v = _series(r, key)
            ax.plot(t, [x * scale for x in v], marker=".", label=label.get(r.approach, r.approach))
        ax.set_xlabel("simulation time (s)")
        ax.set_ylabel(ylabel)
        if logy:
            ax.set_yscale("log")
        if key == "cameras_calibrated" and results:
            ax.axhline(
                results[0].summary["cameras"], color="grey", lw=0.8, ls="--", label="cameras in network"
            )
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{ylabel} — {results[0].summary['dataset']}" if results else ylabel, fontsize=9)
        fig.tight_layout()
        p = out / fname
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    names = [label.get(r.approach, r.approach) for r in results]
    x = range(len(results))
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    w = 0.38
    ax.bar([i - w / 2 for i in x], [r.summary["bits_sent"] for r in results], w, label="sent")
    ax.bar([i + w / 2 for i in x], [r.summary["bits_received"] for r in results], w, label="received")
    ax.set_xticks(list(x), names, fontsize=8, rotation=10)
    ax.set_ylabel("bits (whole network)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    ax.set_title("bits sent and received (Fig. 8)", fontsize=9)
    fig.tight_layout()
    p = out / "fig8_bits.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    paths += _cluster_figures(plt, results, names, out)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.bar(list(x), [r.summary["max_peak_memory_bytes"] / 1024 for r in results])
    ax.set_xticks(list(x), names, fontsize=8, rotation=10)
    ax.set_ylabel("maximum memory per node (KiB of measurements)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, axis="y")
    ax.set_title("maximum memory per node (Fig. 9)", fontsize=9)
    fig.tight_layout()
    p = out / "fig9_memory.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths


def _cluster_figures(plt, results: list, names: list[str], out: Path) -> list[Path]:
    """Bits received split into data and protocol (cluster maintenance), and for the cluster approaches the
    number of clusters and the maintenance messages sent over time."""
    paths = []
    if all("bits_received_data" in r.summary for r in results) and results:
        x = list(range(len(results)))
        data = [r.summary["bits_received_data"] for r in results]
        proto = [r.summary["bits_received_protocol"] for r in results]
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        ax.bar(x, data, label="data (measurements, estimates, intrinsics)")
        ax.bar(x, proto, bottom=data, label="protocol (cluster maintenance)")
        ax.set_xticks(x, names, fontsize=8, rotation=10)
        ax.set_ylabel("bits received (whole network)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, axis="y")
        ax.set_title("bits received: data and protocol", fontsize=9)
        fig.tight_layout()
        p = out / "fig8b_bits_received_split.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    clustered = [(r, n) for r, n in zip(results, names, strict=True) if any("clusters" in row for row in r.timeline)]
    if clustered:
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
        for r, n in clustered:
            t, c = _series(r, "clusters")
            a1.plot(t, c, marker=".", label=n)
            t, m = _series(r, "protocol_messages")
            rate = [math.nan] + [(m[j] - m[j - 1]) / max(t[j] - t[j - 1], 1e-9) for j in range(1, len(m))]
            a2.plot(t, rate, marker=".", label=n)
        a1.set_ylabel("clusters (heads) at the sample")
        a2.set_ylabel("maintenance messages / s")
        a2.set_xlabel("simulation time (s)")
        for a in (a1, a2):
            a.grid(alpha=0.3)
            a.legend(fontsize=8)
        a1.set_title("clusters and cluster-maintenance messages over time", fontsize=9)
        fig.tight_layout()
        p = out / "fig10_clusters.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


class _Loaded:
    def __init__(self, metrics: dict):
        self.summary = metrics["summary"]
        self.timeline = [{k: (math.nan if v is None else v) for k, v in r.items()} for r in metrics["timeline"]]
        self.approach = self.summary["approach"]


def load_results(metrics_paths: list[str | Path], labels: list[str] | None = None) -> list:
    """Results read back from metrics.json files (runs made separately), ready for `write_figures`."""
    import json

    out = []
    for j, p in enumerate(metrics_paths):
        r = _Loaded(json.loads(Path(p).read_text()))
        if labels is not None:
            r.approach = labels[j]
        out.append(r)
    return out
