#!/usr/bin/env python
"""Rerun the measured figures of docs/results.md and rewrite it.

    .venv/bin/python scripts/results.py --old ../camnet-old --jobs 2     # every section (hours on 2 cores)
    .venv/bin/python scripts/results.py --only accuracy,range --jobs 2  # some sections
    .venv/bin/python scripts/results.py --render                        # the page from the stored runs only

Every figure is a `camnet sim run` (or a benchmark) in a subprocess, in `out/results/runs/`; what the tables need
of it (its summary and score, and the commit of the code that ran it) is kept in `docs/results/` beside this page,
one JSON per run, and reused until `--rerun`. A section can so be rerun on its own, in any later checkout:
`--only SECTION` reruns and rewrites that section and keeps the others as the page has them; each section says the
commits its runs were made at. `--old PATH` is a checkout of the code to compare against (e.g.
`git worktree add ../camnet-old <commit>`): the same replay files go through its `camnet sim run`, so the
before/after tables compare the two codes on identical observations and radio seeds. Wall times are only
comparable within one section run on an otherwise idle machine (`--jobs 1` for `speed` and `scale`).

Sections:
  optimum   the 10 m target's yardstick: the exact optimum of the frames one-hop nodes own, per data set
  accuracy  p2p and cluster at 10 m on cube50 seeds 0-7 and on the other wand paths (seeds 0 and 1), old and new
  range     p2p, cluster and the central solve on cube50 seed 0 with a radio that reaches every camera
  speed     the 600 s cube50 p2p run, old and new side by side (new with 1 and 2 workers)
  scale     p2p on cube50, cube200, cube500 with 1 and 2 workers: wall time, steps/s, bits, accuracy
  lan       daemons on loopback in corridors of 6, 12, 24 cameras: subscriptions and bits per node
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STORE = ROOT / "docs" / "results"  # one JSON per run: what the tables need, and the commit that ran it
SECTIONS = ("optimum", "accuracy", "range", "speed", "scale", "lan")
CUBE50_SEEDS = tuple(range(8))
PATHS = ("cube50-waypoints", "cube50-sweeps", "cube50-regions", "cube50-dense")
PATH_SEEDS = (0, 1)  # seed 1 of each path is held out: nothing was tuned on it
FULL_RANGE_M = 30.0  # cube50 seed 0: the farthest pair of cameras that share wand frames is 28.9 m apart
APPROACHES = ("p2p", "cluster")


@dataclass
class Job:
    key: str  # its directory under out/results/runs/ and its file under docs/results/
    argv: list[str]  # after `python`; `{out}` is replaced by the job's cache directory
    code: str = "new"  # "new" (this checkout) or "old" (--old)
    needs: list[tuple[str, int]] = field(default_factory=list)  # the (scenario, seed) data sets it replays


class Runner:
    def __init__(self, out: Path, old: Path | None, jobs: int, rerun: bool) -> None:
        self.out = out
        self.old = old
        self.jobs = jobs
        self.rerun = rerun
        self.lock = threading.Lock()
        self.done = 0
        self.total = 0

    def data_dir(self, name: str, seed: int) -> Path:
        return self.out / "data" / f"{name}-s{seed}"

    def dataset(self, name: str, seed: int) -> Path:
        """The scenario's observation files (written once, by this checkout)."""
        d = self.data_dir(name, seed)
        with self.lock:
            if (d / "ground_truth.json").exists():
                return d
            print(f"  writing {name} seed {seed} to {d}", flush=True)
            subprocess.run([sys.executable, "-m", "camnet", "sim", "scenario", name, "--seed", str(seed),
                            "--out", str(d)], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        return d

    def replay_args(self, name: str, seed: int) -> list[str]:
        from camnet.world.scenarios import load_scenario_config

        d = self.data_dir(name, seed)
        return ["--observations", str(d / "observations.csv"), "--intrinsics", str(d / "intrinsics.json"),
                "--ground-truth", str(d / "ground_truth.json"),
                "--wand-length", repr(load_scenario_config(name).wand_length_m), "--seed", str(seed),
                "--radio-config", str(ROOT / "configs" / "radio.toml")]

    def stored(self, key: str) -> Path:
        return STORE / f"{key}.json"

    def run(self, jobs: list[Job]) -> None:
        todo = [j for j in jobs if self.rerun or not self.stored(j.key).exists()]
        if any(j.code == "old" for j in todo) and self.old is None:
            raise SystemExit("these figures need the code to compare against: --old PATH (a checkout)")
        self.total, self.done = len(todo), 0
        with ThreadPoolExecutor(max_workers=self.jobs) as pool:
            list(pool.map(self._one, todo))

    def _one(self, job: Job) -> None:
        for name, seed in job.needs:
            self.dataset(name, seed)
        d = self.out / "runs" / job.key
        d.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, MPLBACKEND="Agg")
        cwd = ROOT
        if job.code == "old":
            env["PYTHONPATH"] = str(self.old)
            cwd = self.old
        argv = [sys.executable, *(a.replace("{out}", str(d)) for a in job.argv)]
        commit = commit_of(cwd)  # the code the run starts with
        t0 = time.perf_counter()
        with (d / "log.txt").open("w") as log:
            r = subprocess.run(argv, cwd=cwd, env=env, stdout=log, stderr=subprocess.STDOUT)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(f"{job.key} failed (exit {r.returncode}); see {d / 'log.txt'}")
        res: dict = {"argv": job.argv, "code": job.code, "commit": commit, "process_wall_s": wall}
        if (d / "metrics.json").exists():
            metrics = json.loads((d / "metrics.json").read_text())
            res["summary"], res["score"] = metrics["summary"], metrics["score"]
        elif (d / "optimum.json").exists():
            res["optimum"] = json.loads((d / "optimum.json").read_text())
        else:
            res["rows"] = json.loads((d / "rows.json").read_text())
        f = self.stored(job.key)
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(json.dumps(res, indent=1) + "\n")
        with self.lock:
            self.done += 1
            print(f"  [{self.done}/{self.total}] {job.key}: {wall:.0f} s", flush=True)


def commit_of(checkout: Path) -> str:
    """The short commit of a checkout, with `+changes` when its code differs from that commit."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(checkout), *args], capture_output=True, text=True).stdout.strip()

    head = git("rev-parse", "--short", "HEAD") or "?"
    return head + ("+changes" if git("status", "--porcelain", "--", "camnet", "tests/bench") else "")


# ------------------------------------------------------------------------------------------------
# Sections: the jobs, then the markdown
# ------------------------------------------------------------------------------------------------
def sim_run(approach: str, *args: str) -> list[str]:
    return ["-m", "camnet", "sim", "run", "--approach", approach, *args, "--out", "{out}"]


def accuracy_jobs(r: Runner, codes=("old", "new")) -> list[Job]:
    jobs = []
    sets = [("cube50", s) for s in CUBE50_SEEDS] + [(p, s) for p in PATHS for s in PATH_SEEDS]
    for name, seed in sets:
        for a in APPROACHES:
            for code in codes:
                if code == "old" and seed != 0 and name != "cube50":
                    continue  # the held-out seeds check the new defaults; the before/after is on seed 0
                jobs.append(Job(f"accuracy/{code}-{a}-{name}-s{seed}",
                                sim_run(a, *r.replay_args(name, seed)), code, [(name, seed)]))
    return jobs + graph_jobs(r)


def optimum_jobs(r: Runner) -> list[Job]:
    sets = [("cube50", 0)] + [(p, s) for p in PATHS for s in PATH_SEEDS]
    return [Job(f"optimum/{name}-s{seed}", ["tests/bench/bench_one_hop_optimum.py", "--scenario", name, "--seed",
                                           str(seed), "--selections", "3", "--json", "{out}/optimum.json"])
            for name, seed in sets]


def graph_jobs(r: Runner) -> list[Job]:
    """The pose graph alone (the factor solve off), per approach: the yardstick of the bits cap."""
    return [Job(f"accuracy/new-{a}_graph-{name}-s{seed}", sim_run(a, *r.replay_args(name, seed), "--node-param",
                                                                 "factors.enabled=false"), needs=[(name, seed)])
            for a in APPROACHES for name, seed in [("cube50", 0)] + [(p, 0) for p in PATHS]]


def range_jobs(r: Runner) -> list[Job]:
    return [Job(f"range/{a}", sim_run(a, *r.replay_args("cube50", 0), "--range-m", repr(FULL_RANGE_M),
                                      "--workers", "2"), needs=[("cube50", 0)])
            for a in (*APPROACHES, "centralized")]


def speed_jobs(r: Runner) -> list[Job]:
    args = r.replay_args("cube50", 0)
    need = [("cube50", 0)]
    return [Job("speed/old", sim_run("p2p", *args), "old", need),
            Job("speed/new-w1", sim_run("p2p", *args, "--workers", "1"), needs=need),
            Job("speed/new-w2", sim_run("p2p", *args, "--workers", "2"), needs=need)]


SCALE_DURATION_S = 300.0  # of wand per scale run: cube500's 600 s would take hours on 2 cores


def scale_jobs(r: Runner) -> list[Job]:
    return [Job(f"scale/{name}-w{w}", sim_run("p2p", "--scenario", name, "--seed", "0", "--workers", str(w),
                                              "--duration-s", repr(SCALE_DURATION_S),
                                              "--radio-config", str(ROOT / "configs" / "radio.toml")))
            for name in ("cube50", "cube200", "cube500") for w in (1, 2)]


def lan_jobs(r: Runner) -> list[Job]:
    return [Job("lan/bench", ["tests/bench/bench_lan_neighbours.py", "--sizes", "6,12,24", "--json",
                              "{out}/rows.json"])]


def _fmt_mm(s: dict) -> str:
    return f"{s['translation_rmse_m'] * 1e3:.2f}" if s.get("cameras_calibrated") else "—"


def _fmt_deg(s: dict) -> str:
    return f"{s['rotation_rmse_deg']:.4f}" if s.get("cameras_calibrated") else "—"


def _row(s: dict) -> list[str]:
    return [f"{s['cameras_calibrated']}/{s['cameras']}", _fmt_mm(s), _fmt_deg(s),
            f"{s['bits_received'] / 1e6:.1f}", f"{s['max_peak_memory_bytes'] / 1024:.0f}"]


def _table(head: list[str], rows: list[list[str]]) -> str:
    if not rows:
        return "_No run of this table is stored: the command above runs it._"
    out = ["| " + " | ".join(head) + " |", "|" + "|".join(" --- " for _ in head) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def optimum_as_run(r: Runner, res: dict[str, dict], key: str, name: str, seed: int) -> dict | None:
    """The optimum of a data set scored as the online run `key` on the same data is: in the frame of the run's
    reference camera, over the cameras it calibrated (medians over the frame selections, mm and °), raw and after
    the best rigid fit; with the run's own fitted figures beside them."""
    import numpy as np

    from camnet.calib.formats import Calibration, CameraPose, read_ground_truth
    from camnet.calib.score import score

    o = res.get(f"optimum/{name}-s{seed}", {}).get("optimum")
    sc = res.get(key, {}).get("score")
    if not o or "T_world_cam" not in o or not sc:
        return None
    truth = read_ground_truth(r.dataset(name, seed) / "ground_truth.json")
    keys = ("translation_rmse_m", "rotation_rmse_deg", "fitted_translation_rmse_m", "fitted_rotation_rmse_deg")
    scores = []
    for sol in o["T_world_cam"]:
        T = {c: np.asarray(v, dtype=float) for c, v in sol.items()}
        cal = Calibration(sc["reference_camera"], truth.wand_length_m,
                          {c: CameraPose(T[c][:3, :3], T[c][:3, 3]) for c in sc["per_camera"] if c in T})
        scores.append(score(truth, cal))
    out = {k: statistics.median(x[k] for x in scores) for k in keys}
    out["run_fitted"] = (sc["fitted_translation_rmse_m"], sc["fitted_rotation_rmse_deg"])
    return out


def accuracy_md(r: Runner, res: dict[str, dict], old_commit: str) -> str:
    def get(code, a, name, seed):
        return res.get(f"accuracy/{code}-{a}-{name}-s{seed}", {}).get("summary")

    parts = [f"Old code: `{old_commit}`; new: this checkout. Radio 10 m (configs/radio.toml), replayed through "
             "`camnet sim run --observations` (the files `camnet sim scenario` writes), the radio seed = the data "
             "seed. Bits: received by all nodes (Mbit); memory: the largest node's peak (KiB)."]
    for a in APPROACHES:
        rows = []
        for name, seed in [("cube50", s) for s in CUBE50_SEEDS] + [(p, 0) for p in PATHS]:
            o, n = get("old", a, name, seed), get("new", a, name, seed)
            if o is None or n is None:
                continue
            rows.append([f"{name} s{seed}", *_row(o), *_row(n)])
        parts.append(f"### {a}: old → new\n\n" + _table(
            ["data", "old cal.", "old mm", "old °", "old Mbit", "old KiB", "new cal.", "new mm", "new °",
             "new Mbit", "new KiB"], rows))
        sd = [get("new", a, "cube50", s) for s in CUBE50_SEEDS]
        so = [get("old", a, "cube50", s) for s in CUBE50_SEEDS]
        if all(sd) and all(so):
            def spread(v):
                t = [x["translation_rmse_m"] * 1e3 for x in v]
                q = [x["rotation_rmse_deg"] for x in v]
                return (f"median {statistics.median(t):.2f} mm / {statistics.median(q):.4f}°, "
                        f"std {statistics.stdev(t):.2f} mm / {statistics.stdev(q):.4f}°, "
                        f"range {min(t):.2f}–{max(t):.2f} mm / {min(q):.4f}–{max(q):.4f}°")
            parts.append(f"Seed-to-seed (cube50 seeds 0–7): old {spread(so)}; new {spread(sd)}.")
        rows = []
        for name, seed in [("cube50", 0)] + [(p, s) for p in PATHS for s in PATH_SEEDS]:
            n = get("new", a, name, seed)
            if n is None:
                continue
            # the optimum is of the frames p2p's census gives the nodes (the 10 m target's yardstick); the cluster
            # row is scored against the same information
            opt = optimum_as_run(r, res, f"accuracy/new-{a}-{name}-s{seed}", name, seed)
            g = get("new", f"{a}_graph", name, seed)
            ok = opt is not None and n.get("cameras_calibrated")
            ratio = (f"{n['translation_rmse_m'] / opt['translation_rmse_m']:.2f} / "
                     f"{n['rotation_rmse_deg'] / opt['rotation_rmse_deg']:.2f}" if ok else "")
            fitted = (f"{opt['run_fitted'][0] / opt['fitted_translation_rmse_m']:.2f} / "
                      f"{opt['run_fitted'][1] / opt['fitted_rotation_rmse_deg']:.2f}" if ok else "")
            rows.append([f"{name} s{seed}" + (" (held out)" if seed else ""), *_row(n)[:3],
                         f"{opt['translation_rmse_m'] * 1e3:.2f} / {opt['rotation_rmse_deg']:.4f}" if ok else "",
                         ratio, fitted, _row(n)[3],
                         f"{n['bits_received'] / g['bits_received']:.2f}" if g else ""])
        parts.append(f"### {a}, new defaults on every wand path\n\n"
                     + "Optimum: the exact optimum of the frames one-hop nodes own under p2p's census (`optimum` "
                     "section: median of 3 frame selections), scored as the run beside it is (in its reference "
                     "camera's frame, over the cameras it calibrated); the target is ≤ 1.25× it. Fitted: both after "
                     "their best rigid fit to the truth (what is left is the network's shape; the difference is how "
                     "well the reference camera is placed in it). "
                     + "Bits ÷ pose graph: against the same approach with "
                     "`factors.enabled=false` on the same data (the cap is 1.5×).\n\n" + _table(
                         ["data", "calibrated", "mm", "°", "optimum mm / °", "÷ optimum (t / r)",
                          "fitted ÷ optimum fitted", "Mbit", "÷ pose graph"], rows))
    return "\n\n".join(parts)


def range_md(res: dict[str, dict], central: dict | None) -> str:
    rows = []
    for a in (*APPROACHES, "centralized"):
        s = res.get(f"range/{a}", {}).get("summary")
        if s is None:
            continue
        ratio = ""
        if central and s.get("cameras_calibrated"):
            ratio = (f"{s['translation_rmse_m'] / central['translation_rmse_m']:.2f} / "
                     f"{s['rotation_rmse_deg'] / central['rotation_rmse_deg']:.2f}")
        rows.append([a, *_row(s), f"{s['wall_s']:.0f}", ratio])
    head = ["approach", "calibrated", "mm", "°", "Mbit", "KiB", "wall s", "÷ central (t / r)"]
    c = "" if central is None else (f"The central solve on every observation (`camnet.calib.solve`): "
                                    f"{central['translation_rmse_m'] * 1e3:.2f} mm / "
                                    f"{central['rotation_rmse_deg']:.4f}°.\n\n")
    return (f"cube50 seed 0, radio range {FULL_RANGE_M:.0f} m: the radio graph contains the vision graph (the "
            "farthest pair of cameras that share wand frames is 28.9 m apart).\n\n" + c + _table(head, rows))


def speed_md(res: dict[str, dict]) -> str:
    rows = []
    base = res.get("speed/old", {}).get("summary")
    for key, label in (("speed/old", "old"), ("speed/new-w1", "new, 1 worker"), ("speed/new-w2", "new, 2 workers")):
        s = res.get(key, {}).get("summary")
        if s is None:
            continue
        ratio = f"{base['wall_s'] / s['wall_s']:.2f}×" if base else ""
        rows.append([label, f"{s['wall_s']:.0f}", f"{s['steps_per_s']:.1f}", _fmt_mm(s), _fmt_deg(s), ratio])
    return ("The 600 s cube50 seed 0 p2p run at 10 m, one after the other on one machine (`--jobs 1`); wall time of "
            "the simulation loop (metrics.json `wall_s`).\n\n"
            + _table(["code", "wall s", "steps/s", "mm", "°", "speed-up"], rows))


def scale_md(res: dict[str, dict]) -> str:
    rows = []
    for name in ("cube50", "cube200", "cube500"):
        for w in (1, 2):
            s = res.get(f"scale/{name}-w{w}", {}).get("summary")
            if s is None:
                continue
            rows.append([name, str(w), f"{s['wall_s']:.0f}", f"{s['wall_s'] / s['cameras']:.2f}",
                         f"{s['steps_per_s']:.2f}", f"{s['bits_received_per_node'] / 1e6:.2f}",
                         f"{s['cameras_calibrated']}/{s['cameras']}", _fmt_mm(s), _fmt_deg(s)])
    return ("p2p at 10 m on cube50 scaled at equal camera density (configs/scenarios/cube200.toml, cube500.toml), "
            f"{SCALE_DURATION_S:.0f} s of wand each (the one wand visits a smaller part of the larger cubes in it: "
            "the calibrated count says how much).\n\n"
            + _table(["scenario", "workers", "wall s", "wall s / camera", "steps/s", "Mbit received / node",
                      "calibrated", "mm", "°"], rows))


def lan_md(res: dict[str, dict]) -> str:
    r = res.get("lan/bench")
    if r is None:
        return ""
    rows = [[str(x["size"]), x["mode"], f"{x.get('saw_wand', '?')}", f"{x['subscriptions_median']:.0f}",
             f"{x['subscriptions_max']:.0f}", f"{x['rx_bits_per_s_median'] / 1e3:.1f}",
             f"{x['rx_bits_per_s_max'] / 1e3:.1f}", f"{x['neighbours_median']:.0f}", f"{x['neighbours_max']:.0f}"]
            for x in r["rows"]]
    return ("`tests/bench/bench_lan_neighbours.py`: real daemons on loopback Zenoh, mock cameras, corridors where "
            "each camera shares the wand with a few others; neighbours discovered from sightings (the default) "
            "against every present daemon a neighbour, each size run the same way. One wand walks the corridor, so "
            "in a long one a camera sees it for part of the session only: the figures are over the whole wand "
            "session (300 s, from the moment every daemon answers), received bits per node averaged over it, "
            "subscriptions at its end, neighbours over the cameras that saw the wand.\n\n" + _table(
        ["daemons", "neighbours", "saw the wand", "subscriptions (median)", "(max)", "kbit/s received (median)",
         "(max)", "neighbours (median)", "(max)"], rows))


def central_solve(r: Runner) -> dict:
    f = r.stored("range/central")
    if f.exists() and not r.rerun:
        return json.loads(f.read_text())
    from camnet.calib.score import score
    from camnet.calib.solve import solve
    from camnet.sim.network import dataset_from_scenario

    ds = dataset_from_scenario("cube50", 0)
    s = score(ds.truth, solve(ds.obs, ds.intrinsics, ds.wand_length_m).calibration)
    out = {"translation_rmse_m": s["translation_rmse_m"], "rotation_rmse_deg": s["rotation_rmse_deg"],
           "commit": commit_of(ROOT)}
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text(json.dumps(out, indent=1) + "\n")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--old", type=Path, help="checkout of the code to compare against")
    ap.add_argument("--only", default=",".join(SECTIONS), help=f"sections, comma-separated ({', '.join(SECTIONS)})")
    ap.add_argument("--jobs", "-j", type=int, default=1, help="runs at once")
    ap.add_argument("--codes", default="old,new", help="run only these codes' jobs (old, new)")
    ap.add_argument("--match", default="", help="run only the jobs whose key contains one of these "
                    "(comma-separated, e.g. 'new-p2p-cube50-s0,optimum/cube50')")
    ap.add_argument("--rerun", action="store_true", help="ignore cached runs")
    ap.add_argument("--render", action="store_true", help="run nothing: rewrite the sections of --only from "
                    "the stored runs")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "results")
    ap.add_argument("--write", type=Path, default=ROOT / "docs" / "results.md")
    a = ap.parse_args()
    only = [s for s in a.only.split(",") if s]
    bad = [s for s in only if s not in SECTIONS]
    if bad:
        ap.error(f"unknown section {', '.join(bad)}; expected {', '.join(SECTIONS)}")
    r = Runner(a.out, a.old.resolve() if a.old else None, a.jobs, a.rerun)
    makers = {"optimum": optimum_jobs, "accuracy": accuracy_jobs, "range": range_jobs, "speed": speed_jobs,
              "scale": scale_jobs, "lan": lan_jobs}
    res: dict[str, dict] = {}
    commits: dict[str, list[str]] = {}
    for sec in SECTIONS:
        jobs = makers[sec](r)
        if sec in only and not a.render:
            print(f"{sec}: {len(jobs)} runs", flush=True)
            codes = a.codes.split(",")
            match = [m for m in a.match.split(",") if m]
            r.run([j for j in jobs if j.code in codes and (not match or any(m in j.key for m in match))])
        got = {j.key: json.loads(p.read_text()) for j in jobs if (p := r.stored(j.key)).exists()}
        res.update(got)
        commits[sec] = sorted({v.get("commit", "?") for k, v in got.items() if not k.startswith("accuracy/old-")
                               and not k.startswith("speed/old")})
    old_commit = "?"
    if a.old:
        old_commit = subprocess.run(["git", "-C", str(a.old), "rev-parse", "--short", "HEAD"], capture_output=True,
                                    text=True).stdout.strip() or "?"
        STORE.mkdir(parents=True, exist_ok=True)
        (STORE / "old_commit.txt").write_text(old_commit + "\n")
    elif (STORE / "old_commit.txt").exists():
        old_commit = (STORE / "old_commit.txt").read_text().strip()
    central = central_solve(r) if ("range" in only or res.get("range/p2p")) else None

    def cmd(section: str, jobs: int = 2) -> str:
        old_arg = "--old PATH " if section in ("accuracy", "speed") else ""
        made = ", ".join(f"`{c}`" for c in commits[section])
        return (f"`.venv/bin/python scripts/results.py {old_arg}--jobs {jobs} --only {section}` "
                + (f"(runs made at {made})" if made else "(no run stored)"))

    opt_rows = []
    for j in optimum_jobs(r):
        o = res.get(j.key, {}).get("optimum")
        if o:
            c = o["central_mm_deg"]
            opt_rows.append([f"{o['scenario']} s{o['seed']}", f"{c[0]:.2f} / {c[1]:.4f}",
                             ", ".join(f"{t:.2f} / {q:.4f}" for t, q in o["optimum_mm_deg"]),
                             f"{o['median_mm_deg'][0]:.2f} / {o['median_mm_deg'][1]:.4f}",
                             f"{1.25 * o['median_mm_deg'][0]:.2f} / {1.25 * o['median_mm_deg'][1]:.4f}"])
    intro = ("Written by `scripts/results.py` from its runs (stored in `docs/results/`); every section says the "
             "command that reruns it and the commits its runs were made at. The simulator's figures are for the "
             "defaults in docs/node_parameters.md. A table lists the stored runs; one missing is not yet run.")
    sections = {  # heading, and the body made only for the sections asked for
        "optimum": ("## The 10 m target: the optimum of what one-hop nodes own", lambda: cmd("optimum")
                    + "\n\n`tests/bench/bench_one_hop_optimum.py` per data set, radio 10 m: the node's frame policy "
                    "(its multi-view frames, 1000 kept, owned by the census) replayed offline and all owned frames "
                    "solved by one bundle adjustment. Errors here are in camera 0's frame over every camera; the "
                    "accuracy tables score the same solutions as the run beside them is scored.\n\n"
                    + _table(["data", "central solve mm / °", "optimum per selection", "median", "target (1.25×)"],
                             opt_rows)),
        "accuracy": ("## Accuracy, bits and memory at 10 m: old and new code on the same data",
                     lambda: cmd("accuracy") + "\n\n" + accuracy_md(r, res, old_commit)),
        "range": ("## A radio that reaches every camera", lambda: cmd("range") + "\n\n" + range_md(res, central)),
        "speed": ("## Simulator speed", lambda: cmd("speed", 1) + "\n\n" + speed_md(res)),
        "scale": ("## Scale", lambda: cmd("scale", 1) + "\n\n" + scale_md(res)),
        "lan": ("## Daemons on a LAN without a neighbour list", lambda: cmd("lan", 1) + "\n\n" + lan_md(res)),
    }
    kept = _sections(a.write.read_text()) if a.write.exists() else {}
    md = ["# Measured results", intro]
    for sec in SECTIONS:  # the sections not asked for stay as the page has them
        heading, body = sections[sec]
        md.append(kept[heading] if sec not in only and heading in kept else heading + "\n\n" + body())
    ours = {heading for heading, _ in sections.values()}
    md += [text for heading, text in kept.items() if heading not in ours]  # sections other scripts write, kept
    a.write.write_text("\n\n".join(md) + "\n")
    print(f"wrote {a.write}")


def _sections(text: str) -> dict[str, str]:
    """A page's `## ` sections by their heading line, each with its heading."""
    parts = text.split("\n## ")
    return {("## " + p).split("\n", 1)[0]: ("## " + p).rstrip("\n") for p in parts[1:]}


if __name__ == "__main__":
    main()
