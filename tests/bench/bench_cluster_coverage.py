"""Clustering protocol over many random worlds: invariant violations, coverage time, transfers.

Runs the property test's own generator and checks (tests/node/test_cluster_protocol_properties.py,
``simulate``) on ``--examples`` hypothesis-drawn worlds — unit-disk topologies of 3–12 cameras, smooth
wand walks, one or two wands, 0–30 % loss, 0–2 steps of extra delay, max_members 2 or 64 — and prints how many broke an
invariant, the distribution of the time to cover every seeing group after the wands stop (against
the test's bound as baseline), and how handoffs and merges ended.

    .venv/bin/python tests/bench/bench_cluster_coverage.py --examples 4000
"""

from __future__ import annotations

import argparse
import importlib.util
import pathlib
import statistics
from collections import Counter

from hypothesis import HealthCheck, given, settings

from camnet.node.clustering import StateReceived, StateTransferDone

PROPS = pathlib.Path(__file__).resolve().parents[1] / "node" / "test_cluster_protocol_properties.py"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--examples", type=int, default=1000)
    args = ap.parse_args()
    spec = importlib.util.spec_from_file_location("cluster_props", PROPS)
    props = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(props)

    covered, by_loss, by_delay, by_cap, failing, tally = [], {}, {}, {}, [], Counter()

    @settings(max_examples=args.examples, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(props.worlds())
    def run(world):
        net, problems, covered_after = props.simulate(world)
        if problems or covered_after is None:
            failing.append((world["loss"], world["max_extra_delay_steps"], world["max_members"], problems[:3],
                            covered_after))
            return
        steps = covered_after
        covered.append(steps)
        by_loss.setdefault(world["loss"], []).append(steps)
        by_delay.setdefault(world["max_extra_delay_steps"], []).append(steps)
        by_cap.setdefault(world["max_members"], []).append(steps)
        for r in net.log:
            for outs in r.outputs.values():
                for o in outs:
                    if isinstance(o, StateReceived):
                        tally[f"{o.kind} delivered"] += 1
                    elif isinstance(o, StateTransferDone):
                        tally[f"{o.kind} {'confirmed' if o.confirmed else 'unconfirmed'}"] += 1

    run()
    bound = props.steps_for(props.LIVENESS_S, props.DT_S)
    print(f"{args.examples} worlds: {len(failing)} broke an invariant or were not covered in time")
    for f in failing[:5]:
        print("  ", f)
    if covered:
        q = statistics.quantiles(covered, n=100)
        print(f"steps ({props.DT_S * 1000:.0f} ms) after the wands stop until every seeing group is covered: "
              f"median {statistics.median(covered)}, p99 {q[98]:.0f}, max {max(covered)}; "
              f"test bound {bound} (max/bound {max(covered) / bound:.2f})")
        for loss in sorted(by_loss):
            v = by_loss[loss]
            print(f"   loss {loss:.1f}: n={len(v)}, median {statistics.median(v)}, max {max(v)}")
        for delay in sorted(by_delay):
            v = by_delay[delay]
            print(f"   extra delay up to {delay} step(s): n={len(v)}, median {statistics.median(v)}, max {max(v)}")
        for cap in sorted(by_cap):
            v = by_cap[cap]
            print(f"   max_members {cap}: n={len(v)}, median {statistics.median(v)}, max {max(v)}")
    print("transfers:", dict(sorted(tally.items())))


if __name__ == "__main__":
    main()
