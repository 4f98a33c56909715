"""Fuzzing campaign over every parser of tests/fuzz/parsers.py (the suite's strategies): N inputs each, and the
table of parser, inputs fuzzed, errors (the documented kind), valid results, crashes (must be 0).

    MALLOC_CHECK_=3 OMP_NUM_THREADS=1 python -W error::RuntimeWarning tests/bench/bench_fuzz.py --examples 3000 --seed 1

(MALLOC_CHECK_=3: glibc aborts at the first heap corruption, so a native library writing past a buffer fails
the run where it happens; -W error::RuntimeWarning: an overflow or invalid value counts as a crash, as in the
suite.) About 35 s per parser per 3000 inputs on one core.

A crash (another exception type, a hang over parsers.HANG_S, a brain that does not count a dropped message) is
counted, its first occurrence printed, and the exit code is 1.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from hypothesis import HealthCheck, given, seed, settings

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fuzz"))
from parsers import CrashError, outcome_counts, targets


def campaign(target, examples: int, seed_: int) -> dict:
    counts = {"ok": 0, "error": 0, "crash": 0, "messages": 0, "dropped": 0}
    first: list[str] = []

    @seed(seed_)
    @settings(max_examples=examples, deadline=None, database=None, derandomize=False,
              suppress_health_check=list(HealthCheck))
    @given(target.strategy)
    def run(x):
        try:
            kind, parsed = outcome_counts(target, x)
            counts[kind] += 1
            for k, v in parsed.items():
                counts[k] += v
        except CrashError as e:
            counts["crash"] += 1
            if not first:
                first.append(str(e))

    target.warm()
    t0 = time.perf_counter()
    run()
    counts["s"] = time.perf_counter() - t0
    counts["first"] = first[0] if first else ""
    return counts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--examples", type=int, default=1000, help="inputs per parser (default 1000)")
    ap.add_argument("--seed", type=int, default=0, help="hypothesis seed (default 0)")
    ap.add_argument("--only", default="", help="run only the parsers whose name contains this text")
    a = ap.parse_args()
    rows = []
    for t in targets():
        if a.only and a.only not in t.name:
            continue
        c = campaign(t, a.examples, a.seed)
        rows.append((t, c))
        print(f"  {t.name}: {c['ok'] + c['error'] + c['crash']} inputs, {c['crash']} crashes, {c['s']:.1f} s",
              file=sys.stderr, flush=True)
        if c["first"]:
            print(f"    first crash: {c['first']}", file=sys.stderr)
    print(f"\n{a.examples} examples per parser requested, seed {a.seed}\n")
    print("| parser | inputs | fuzzed | errors (kind) | valid | crashes | s |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for t, c in rows:
        n = c["ok"] + c["error"] + c["crash"]
        if t.expected:
            err, ok = f"{c['error']} ({'/'.join(e.__name__ for e in t.expected)})", str(c["ok"])
        else:  # a brain: no error is expected, its drops are counted
            err, ok = f"{c['dropped']} of {c['messages']} messages dropped, counted", f"{c['ok']} sequences"
        print(f"| {t.name} | {t.inputs} | {n} | {err} | {ok} | {c['crash']} | {c['s']:.0f} |")
    return 1 if any(c["crash"] for _, c in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
