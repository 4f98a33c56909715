"""ROC of the vision graph from feature digests on the textured world (issue 21; paper 001 §III-C, Fig. 5).

    OMP_NUM_THREADS=1 PYTHONPATH=. python tests/bench/bench_vision_graph_roc.py [--out docs/results/vision_graph]

Scenes: every kind ("building", "room", "courtyard"), seeds 0-3, 22 views of 640×480, `render_view` with its
default noise (σ = 2 grey levels). Every ordered pair i → j is scored by `match_digest` (i's digest, decoded from
its wire bytes, against j's full SIFT list) and every undirected pair is labelled by `true_vision_graph`. For a fixed
digest length L (≈ 10.5 kB and ≈ 5 kB, `digest_length_bytes`), several (M, K) trade features against components;
a reference curve sends every feature with all 128 components (the paper's "ideal" line, ≈ 130 kB a digest).

The undirected pair's score is the min or the max of its two directed scores (`pair_score`), and "one-way" scores
each ordered pair alone (what one message gives a receiver that decides without the reply). P_d is the share of
true edges whose score is ≥ τ, P_fa the share of non-edges; P_fa' counts only the pairs with no alike overlap at
all (the truth's "weak" pairs, 0 < overlap < 10 % of an image, are non-edges for P_fa, left out of P_fa').
"wrong" counts the decided edges most of whose correspondences are wrong (< 50 % within 3 px of the true
correspondence, `backproject` then `project`).

Choice, made on the tuning seeds (0, 1) only and then reported on the held-out seeds (2, 3): for each (M, K) and
rule, τ* is the smallest τ with P_fa ≤ 0.05 (the paper's example operating point, p_fa = 0.05); the operating point
is the (M, K, rule) of the largest P_d at its τ*; the ≈ 5 kB group's best is taken instead of the ≈ 10.5 kB group's
when its P_d is within 0.02 (half the bits for the same detection).

Per-image SIFT and each configuration's score matrix are cached (--cache, default ~/.cache/camnet/vision_graph_roc),
keyed by the scene, the options and the source of the code that computes them: a cold run takes ≈ 10 min on one
shared core (`--kinds K --tune-seeds S --hold-seeds S'` runs of 1.3-2.8 min fill the cache), a warm one 15 s. It
asserts nothing; it prints tables and writes roc_10kB.png, roc_5kB.png and roc_rules.png to --out.
"""

from __future__ import annotations

import argparse
import hashlib
import inspect
import itertools
import math
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from camnet import wire
from camnet.vision import digest as digest_mod
from camnet.vision import matching as matching_mod
from camnet.vision.digest import DigestOptions, ImageFeatures, build_digest, digest_length_bytes, extract_features
from camnet.vision.matching import match_digest, pair_score
from camnet.world import textured, textures
from camnet.world.textured import backproject, make_scene, project, render_view, true_vision_graph, view_overlap

P_FA_TARGET = 0.05
SAME_P_D = 0.02
RULES = ("min", "max", "one-way")
TUNE_SEEDS = (0, 1)
HOLD_SEEDS = (2, 3)
CORRECT_PX = 3.0


@dataclass(frozen=True)
class Config:
    group: str  # "10kB", "5kB" or "ref"
    n_features: int
    n_dims: int

    @property
    def label(self) -> str:
        m = "all" if self.group == "ref" else str(self.n_features)
        return f"M={m} K={self.n_dims}"

    @property
    def length_bytes(self) -> int | None:
        return None if self.group == "ref" else digest_length_bytes(self.n_features, self.n_dims)


def _m_for(length_bytes: int, k: int) -> int:
    """The M whose digest of K components is nearest `length_bytes` long."""
    return round((length_bytes - digest_length_bytes(0, k)) / (k + 4))


L_10K = digest_length_bytes(256, 24)  # 10 479 bytes: the digest length of the paper's Fig. 3 digest (M = 256)
L_5K = 5000
CONFIGS = ([Config("10kB", _m_for(L_10K, k), k) for k in (8, 12, 16, 24, 32)]
           + [Config("5kB", _m_for(L_5K, k), k) for k in (8, 12, 16, 24)]
           + [Config("ref", 0xFFFF, 128)])


# ---- caching --------------------------------------------------------------------------------------------------
def _source_hash(*objs) -> str:
    h = hashlib.sha1()
    for o in objs:
        h.update(inspect.getsource(o).encode())
    import cv2

    h.update(cv2.__version__.encode())
    return h.hexdigest()[:12]


# what a feature list depends on: the world, the renderer, SIFT and the strength
FEATURE_CODE = _source_hash(textured, textures, digest_mod.extract_features, digest_mod.gradient_strength)
# what a score depends on beyond the features: selection, PCA, quantisation, the wire, matching
MATCH_CODE = _source_hash(digest_mod.kd_cells, digest_mod._unique_positions, digest_mod.kd_select,
                          digest_mod.pca_basis, digest_mod.build_digest, digest_mod.FeatureDigestMsg,
                          digest_mod._scale_f16, digest_mod._codes_i8, matching_mod.match_digest,
                          matching_mod.descriptor_distances, matching_mod._two_nearest, matching_mod._position_ids,
                          matching_mod._one_to_one, matching_mod._homog, matching_mod.epipolar_distances,
                          matching_mod.fundamental_magsac, matching_mod._empty)


@dataclass(frozen=True)
class Spec:
    kind: str
    seed: int
    n_views: int
    width: int = 640
    height: int = 480

    @property
    def name(self) -> str:
        return f"{self.kind}-s{self.seed}-v{self.n_views}-{self.width}x{self.height}"


@dataclass
class SceneData:
    spec: Spec
    scene: textured.TexturedScene
    features: list[ImageFeatures]
    sift_s: np.ndarray  # per image (from the run that computed them)
    render_s: np.ndarray
    edge: np.ndarray  # (n, n) bool: the true vision graph
    alike_min: np.ndarray  # (n, n): min(O[i, j], O[j, i]), alike overlap
    covis_min: np.ndarray  # (n, n): min of plain co-visibility


def load_scene(spec: Spec, cache: Path) -> SceneData:
    scene = make_scene(spec.kind, spec.n_views, spec.seed, width=spec.width, height=spec.height)
    n = spec.n_views
    path = cache / f"features-{spec.name}-{FEATURE_CODE}.npz"
    if path.is_file():
        z = np.load(path)
        feats = []
        for i in range(n):
            feats.append(ImageFeatures(z[f"xy{i}"], z[f"desc{i}"].astype(np.float32), z[f"strength{i}"],
                                       z[f"size{i}"], spec.width, spec.height))
        sift_s, render_s = z["sift_s"], z["render_s"]
    else:
        feats, sift_s, render_s, arrays = [], np.zeros(n), np.zeros(n), {}
        for i in range(n):
            t0 = time.perf_counter()
            img = render_view(scene, i)
            t1 = time.perf_counter()
            f = extract_features(img)
            t2 = time.perf_counter()
            render_s[i], sift_s[i] = t1 - t0, t2 - t1
            desc_u8 = f.descriptors.astype(np.uint8)
            if not np.array_equal(desc_u8, f.descriptors):  # OpenCV's SIFT descriptors are integers 0..255
                raise SystemExit("SIFT descriptors are not integers 0..255: the cache cannot store them as u8")
            arrays.update({f"xy{i}": f.xy_px, f"desc{i}": desc_u8, f"strength{i}": f.strength, f"size{i}": f.size_px})
            feats.append(f)
        cache.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, sift_s=sift_s, render_s=render_s, **arrays)
        os.replace(tmp, path)
    edge = np.zeros((n, n), bool)
    for a, b in true_vision_graph(scene):
        edge[a, b] = edge[b, a] = True
    oa, ov = view_overlap(scene), view_overlap(scene, alike=False)
    return SceneData(spec, scene, feats, sift_s, render_s, edge, np.minimum(oa, oa.T), np.minimum(ov, ov.T))


@dataclass
class Scores:
    S: np.ndarray  # (n, n) int: S[i, j] the score of i's digest in j
    correct: np.ndarray  # (n, n): share of the correspondences within CORRECT_PX of the truth (NaN if none)
    digest_s: np.ndarray  # (n,) build + encode + decode per image
    match_s: np.ndarray  # (n, n) per ordered pair
    n_features: np.ndarray  # (n,) features in each digest


def _options(cfg: Config) -> DigestOptions:
    return DigestOptions(n_features=cfg.n_features, n_dims=cfg.n_dims, n_cells=16)


def _correct_share(scene, i: int, j: int, xy_i: np.ndarray, xy_j: np.ndarray) -> float:
    if len(xy_i) == 0:
        return math.nan
    X, plane = backproject(scene, i, xy_i)
    ok = (plane >= 0) & textured.visible(scene, j, np.nan_to_num(X))
    err = np.linalg.norm(project(scene, j, np.nan_to_num(X)) - xy_j, axis=1)
    return float(np.mean(ok & (err < CORRECT_PX)))


def score_scene(data: SceneData, cfg: Config, cache: Path, *, progress: bool = True) -> Scores:
    opts = _options(cfg)
    # the score does not depend on the edge decision's options (τ, rule), so their defaults stay out of the key
    fields = {k: v for k, v in asdict(opts).items() if k not in ("edge_threshold", "edge_rule")}
    key = hashlib.sha1(repr((sorted(fields.items()), MATCH_CODE, FEATURE_CODE)).encode()).hexdigest()[:12]
    path = cache / f"scores-{data.spec.name}-{cfg.group}-M{cfg.n_features}-K{cfg.n_dims}-{key}.npz"
    if path.is_file():
        z = np.load(path)
        return Scores(z["S"], z["correct"], z["digest_s"], z["match_s"], z["n_features"])
    n = data.spec.n_views
    digests, digest_s = [], np.zeros(n)
    for i, f in enumerate(data.features):
        t0 = time.perf_counter()
        digests.append(wire.decode(wire.encode(build_digest(f, opts, sender=i))))  # what a receiver gets
        digest_s[i] = time.perf_counter() - t0
    S, correct, match_s = np.zeros((n, n), int), np.full((n, n), np.nan), np.zeros((n, n))
    t_start = time.perf_counter()
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            t0 = time.perf_counter()
            r = match_digest(digests[i], data.features[j], opts)
            match_s[i, j] = time.perf_counter() - t0
            S[i, j] = r.score
            correct[i, j] = _correct_share(data.scene, i, j, r.xy_sender_px, r.xy_receiver_px)
        if progress:
            print(f"\r    {data.spec.name} {cfg.label}: {i + 1}/{n} senders, {time.perf_counter() - t_start:.0f} s",
                  end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    n_feat = np.array([d.n_features for d in digests])
    cache.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, S=S, correct=correct, digest_s=digest_s, match_s=match_s, n_features=n_feat)
    os.replace(tmp, path)
    return Scores(S, correct, digest_s, match_s, n_feat)


# ---- pooled trials ------------------------------------------------------------------------------------------------
@dataclass
class Trials:
    """Pooled pairs of several scenes under one rule: score, label, no-alike-overlap flag, correct share."""

    score: np.ndarray
    edge: np.ndarray
    unrelated: np.ndarray  # no alike overlap at all
    share_nothing: np.ndarray  # no co-visible surface at all
    correct: np.ndarray
    overlap: np.ndarray  # min(O[i, j], O[j, i]), alike


def trials(items: list[tuple[SceneData, Scores]], rule: str) -> Trials:
    keys = ("score", "edge", "unrelated", "share_nothing", "correct", "overlap")
    out: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    for data, sc in items:
        n = data.spec.n_views
        if rule == "one-way":
            i, j = np.nonzero(~np.eye(n, dtype=bool))
            s, c = sc.S[i, j], sc.correct[i, j]
        else:
            i, j = np.triu_indices(n, 1)
            s = pair_score(sc.S[i, j], sc.S[j, i], rule)
            # the correct share of the direction that decides (the smaller for min, the larger for max)
            pick_ij = (sc.S[i, j] <= sc.S[j, i]) if rule == "min" else (sc.S[i, j] >= sc.S[j, i])
            c = np.where(pick_ij, sc.correct[i, j], sc.correct[j, i])
        out["score"].append(s)
        out["edge"].append(data.edge[i, j])
        out["unrelated"].append(data.alike_min[i, j] == 0)
        out["share_nothing"].append(data.covis_min[i, j] == 0)
        out["correct"].append(c)
        out["overlap"].append(data.alike_min[i, j])
    return Trials(*(np.concatenate(out[k]) for k in keys))


def rates(t: Trials, tau: int) -> dict[str, float]:
    on = t.score >= tau
    neg = ~t.edge
    return {
        "p_d": float(on[t.edge].mean()) if t.edge.any() else math.nan,
        "p_fa": float(on[neg].mean()) if neg.any() else math.nan,
        "p_fa_unrel": float(on[t.unrelated].mean()) if t.unrelated.any() else math.nan,
        "wrong": int((on & (np.nan_to_num(t.correct, nan=0.0) < 0.5)).sum()),
        "n_on": int(on.sum()),
    }


def tau_at(t: Trials, p_fa_max: float) -> int:
    """The smallest τ ≥ 1 whose P_fa ≤ p_fa_max."""
    neg = t.score[~t.edge]
    for tau in range(1, int(t.score.max(initial=0)) + 2):
        if (neg >= tau).mean() <= p_fa_max:
            return tau
    return int(t.score.max(initial=0)) + 1


def roc(t: Trials) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return matching_mod.roc_curve(t.score, t.edge)


# ---- report ---------------------------------------------------------------------------------------------------
def _fmt_rates(r: dict[str, float]) -> str:
    return f"{r['p_d']:.3f}  {r['p_fa']:.3f}  {r['p_fa_unrel']:.3f}  {r['wrong']:5d}"


def _roc_xy(t: Trials) -> tuple[np.ndarray, np.ndarray]:
    """P_fa, P_d from τ = 1 upwards, with the (1, 1) corner of τ = 0 (every pair an edge)."""
    _, pd, pfa = roc(t)
    return np.r_[1.0, pfa], np.r_[1.0, pd]


def _axes(ax, title: str) -> None:
    ax.axvline(P_FA_TARGET, color="grey", lw=0.6, ls="--")
    ax.set_xlim(0, 0.3)
    ax.set_ylim(0.4, 1.0)
    ax.set_xlabel("P_fa (non-edges with score ≥ τ)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)


def plot_group(path: Path, curves: dict[Config, tuple[Trials, Trials]], chosen: tuple[Config, str, int],
               title: str, seeds: tuple[list[int], list[int]]) -> None:
    """Two panels, tuning and held-out seeds: one ROC per (M, K) under the chosen rule, the operating point marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(10.0, 4.3), dpi=100, sharey=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    cfg_c, _, tau_c = chosen
    for p, (ax, which) in enumerate(zip(axs, ("tuning", "held-out"), strict=True)):
        for k, (cfg, pair) in enumerate(curves.items()):
            ref = cfg.group == "ref"
            lab = f"{cfg.label}, L = {cfg.length_bytes} B" if not ref else "all features, K = 128 (≈ 130 kB)"
            x, y = _roc_xy(pair[p])
            ax.plot(x, y, "--" if ref else "-", color="black" if ref else colours[k % len(colours)],
                    lw=1.0 if ref else 1.5, label=lab)
        if cfg_c in curves:
            r = rates(curves[cfg_c][p], tau_c)
            ax.plot(r["p_fa"], r["p_d"], "o", color="black", ms=8, mfc="none", mew=1.6,
                    label=f"τ = {tau_c}: P_d {r['p_d']:.2f}, P_fa {r['p_fa']:.3f}")
        _axes(ax, f"{which} seeds {seeds[p]}")
        ax.legend(fontsize=7, loc="lower right")
    axs[0].set_ylabel("P_d (true edges with score ≥ τ)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_rules(path: Path, items_t, items_h, cfg: Config, chosen_tau: int, chosen_rule: str,
               seeds: tuple[list[int], list[int]]) -> None:
    """The chosen (M, K) under each rule, tuning and held-out seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(10.0, 4.3), dpi=100, sharey=True)
    for p, (ax, its, which) in enumerate(zip(axs, (items_t, items_h), ("tuning", "held-out"), strict=True)):
        for rule, col in zip(RULES, ("C0", "C1", "C2"), strict=True):
            t = trials(its, rule)
            x, y = _roc_xy(t)
            ax.plot(x, y, "-", color=col, lw=1.5, label=f"{rule}" + (" (each ordered pair)" if rule == "one-way"
                                                                     else " of the two directed scores"))
            if rule == chosen_rule:
                r = rates(t, chosen_tau)
                ax.plot(r["p_fa"], r["p_d"], "o", color="black", mfc="none", ms=8, mew=1.6, label=f"τ = {chosen_tau}")
        _axes(ax, f"{which} seeds {seeds[p]}")
        ax.legend(fontsize=7, loc="lower right")
    axs[0].set_ylabel("P_d")
    fig.suptitle(f"Edge rule, {cfg.label} (L = {cfg.length_bytes} B)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kinds", nargs="+", default=list(textured.KINDS))
    ap.add_argument("--views", type=int, default=22)
    ap.add_argument("--tune-seeds", type=int, nargs="+", default=list(TUNE_SEEDS))
    ap.add_argument("--hold-seeds", type=int, nargs="+", default=list(HOLD_SEEDS))
    ap.add_argument("--no-ref", action="store_true", help="skip the all-features reference (the slowest curve)")
    ap.add_argument("--cache", type=Path, default=Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
                    / "camnet" / "vision_graph_roc")
    ap.add_argument("--out", type=Path, default=None, help="directory for the PNGs (none written without it)")
    args = ap.parse_args()

    configs = [c for c in CONFIGS if not (args.no_ref and c.group == "ref")]
    t_all = time.perf_counter()
    specs = {s: [Spec(k, s, args.views) for k in args.kinds] for s in (*args.tune_seeds, *args.hold_seeds)}
    scenes: dict[Spec, SceneData] = {}
    for seed_specs in specs.values():
        for spec in seed_specs:
            t0 = time.perf_counter()
            scenes[spec] = load_scene(spec, args.cache)
            print(f"  scene {spec.name}: {scenes[spec].edge.sum() // 2} true edges, "
                  f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
    results: dict[tuple[Config, Spec], Scores] = {}
    for cfg in configs:
        for spec, data in scenes.items():
            results[cfg, spec] = score_scene(data, cfg, args.cache)

    tune_specs = [s for seed in args.tune_seeds for s in specs[seed]]
    hold_specs = [s for seed in args.hold_seeds for s in specs[seed]]

    def items(cfg: Config, which: list[Spec]) -> list[tuple[SceneData, Scores]]:
        return [(scenes[s], results[cfg, s]) for s in which]

    # ---- the scenes
    print(f"Scenes ({args.views} views, 640×480, noise σ = 2): tuning seeds {args.tune_seeds}, held-out "
          f"{args.hold_seeds}")
    for spec, d in scenes.items():
        n = spec.n_views
        iu = np.triu_indices(n, 1)
        e = d.edge[iu]
        weak = (~e) & (d.alike_min[iu] > 0)
        print(f"  {spec.name:28s} edges {e.sum():3d} / {len(e)} pairs, weak non-edges {weak.sum():3d}, "
              f"SIFT features {np.mean([len(f) for f in d.features]):.0f} an image (min "
              f"{min(len(f) for f in d.features)})")

    # ---- the choice on the tuning seeds
    print(f"\nOperating points: τ* = smallest τ with P_fa ≤ {P_FA_TARGET} on the tuning seeds; P_d, P_fa, "
          "P_fa' (no alike overlap), wrong (edges with < 50 % correct correspondences)")
    print(f"{'config':16s} {'L (B)':>6s} {'rule':8s} {'τ*':>3s} | tuning: P_d   P_fa   P_fa'  wrong | "
          "held-out: P_d   P_fa   P_fa'  wrong")
    best: dict[str, tuple[float, Config, str, int]] = {}
    for cfg in configs:
        for rule in RULES:
            t = trials(items(cfg, tune_specs), rule)
            h = trials(items(cfg, hold_specs), rule)
            tau = tau_at(t, P_FA_TARGET)
            a, b = rates(t, tau), rates(h, tau)
            print(f"{cfg.label:16s} {cfg.length_bytes or 0:6d} {rule:8s} {tau:3d} | {_fmt_rates(a)} | "
                  f"{_fmt_rates(b)}")
            if cfg.group != "ref" and rule != "one-way" and (cfg.group not in best or a["p_d"] > best[cfg.group][0]):
                best[cfg.group] = (a["p_d"], cfg, rule, tau)
    pick = best["10kB"]
    if "5kB" in best and best["5kB"][0] >= best["10kB"][0] - SAME_P_D:
        pick = best["5kB"]
    _, cfg_c, rule_c, tau_c = pick
    L = cfg_c.length_bytes
    print(f"\nChosen on the tuning seeds: {cfg_c.label}, rule {rule_c}, τ = {tau_c}; L = {L} bytes = {8 * L} bits "
          f"(best of the 10.5 kB group: {best['10kB'][1].label} {best['10kB'][2]} τ={best['10kB'][3]} "
          f"P_d {best['10kB'][0]:.3f}; 5 kB group: {best['5kB'][1].label} {best['5kB'][2]} τ={best['5kB'][3]} "
          f"P_d {best['5kB'][0]:.3f})")
    for which, sp in (("tuning", tune_specs), ("held-out", hold_specs)):
        r = rates(trials(items(cfg_c, sp), rule_c), tau_c)
        print(f"  {which:8s}: P_d {r['p_d']:.3f}  P_fa {r['p_fa']:.3f}  P_fa' {r['p_fa_unrel']:.3f}  "
              f"wrong {r['wrong']}  edges decided {r['n_on']}")
    print("  per kind, held-out seeds:")
    for kind in args.kinds:
        r = rates(trials(items(cfg_c, [s for s in hold_specs if s.kind == kind]), rule_c), tau_c)
        print(f"    {kind:10s} P_d {r['p_d']:.3f}  P_fa {r['p_fa']:.3f}  P_fa' {r['p_fa_unrel']:.3f}  "
              f"wrong {r['wrong']}")

    # ---- what is missed and what is found falsely, by the pair's overlap
    bins = (0.0, 1e-9, 0.05, 0.10, 0.15, 0.25, 1.01)
    print(f"\nBy the pair's alike overlap min(O[i,j], O[j,i]) (the truth's edge: ≥ 0.10), {cfg_c.label}, rule "
          f"{rule_c}, τ = {tau_c}: share of the pairs found (tuning | held-out), pairs")
    for lo, hi in itertools.pairwise(bins):
        cells = []
        for sp in (tune_specs, hold_specs):
            t = trials(items(cfg_c, sp), rule_c)
            sel = (t.overlap >= lo) & (t.overlap < hi)
            cells.append(f"{(t.score[sel] >= tau_c).mean() if sel.any() else math.nan:.3f} ({sel.sum():4d})")
        what = "0 (nothing alike)" if hi <= 1e-9 else f"[{lo:.2f}, {min(hi, 1.0):.2f})"
        print(f"  {what:18s} {cells[0]} | {cells[1]}")

    # ---- unrelated pairs stay low
    print("\nHighest score of a pair sharing no co-visible surface (all seeds, either direction), and the share of "
          "correct correspondences on decided non-edges:")
    for cfg in configs:
        t = trials(items(cfg, tune_specs + hold_specs), "one-way")
        nothing = t.score[t.share_nothing]
        on = (t.score >= tau_c) & ~t.edge
        corr = t.correct[on]
        print(f"  {cfg.label:16s} max {nothing.max(initial=0):3d} (p99 {np.percentile(nothing, 99):.0f}) over "
              f"{len(nothing)} ordered pairs; non-edges at τ={tau_c}: {on.sum():4d}, median correct share "
              f"{np.nanmedian(corr) if len(corr) else math.nan:.2f}")

    # ---- cost
    print("\nCost (one shared core; this run's cache may hold times from an earlier run):")
    all_d = list(scenes.values())
    print(f"  render {1e3 * np.median(np.concatenate([d.render_s for d in all_d])):.0f} ms, SIFT + strength "
          f"{1e3 * np.median(np.concatenate([d.sift_s for d in all_d])):.0f} ms an image (median)")
    for cfg in configs:
        sc = [results[cfg, s] for s in scenes]
        ms = np.concatenate([s.match_s[~np.eye(len(s.S), dtype=bool)] for s in sc])
        print(f"  {cfg.label:16s} digest {1e3 * np.median(np.concatenate([s.digest_s for s in sc])):5.1f} ms, "
              f"match {1e3 * np.median(ms):5.1f} ms median ({1e3 * np.percentile(ms, 90):5.1f} p90) a pair, "
              f"features a digest {np.mean(np.concatenate([s.n_features for s in sc])):.0f}")

    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        ref = [c for c in configs if c.group == "ref"]
        seeds = (list(args.tune_seeds), list(args.hold_seeds))
        for group, length in (("10kB", L_10K), ("5kB", L_5K)):
            cs = [c for c in configs if c.group == group] + ref
            curves = {c: (trials(items(c, tune_specs), rule_c), trials(items(c, hold_specs), rule_c)) for c in cs}
            plot_group(args.out / f"roc_{group}.png", curves, (cfg_c, rule_c, tau_c),
                       f"Vision graph ROC at L ≈ {length} bytes, rule {rule_c}: {', '.join(args.kinds)}, "
                       f"{args.views} views, 640×480", seeds)
        plot_rules(args.out / "roc_rules.png", items(cfg_c, tune_specs), items(cfg_c, hold_specs), cfg_c, tau_c,
                   rule_c, seeds)
        for p in sorted(args.out.glob("roc_*.png")):
            print(f"wrote {p} ({p.stat().st_size // 1024} kB)")
    print(f"\n{time.perf_counter() - t_all:.0f} s")


if __name__ == "__main__":
    main()
