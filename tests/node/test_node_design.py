"""The node's shape: a restored node equals the original in every field of every part (so a field left out of its
part's saved state fails here), the parameter page is generated from the config, imports point one way, and every
error the node raises on purpose derives from the project's root."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
from pathlib import Path

import numpy as np
import pytest

from camnet import state
from camnet.errors import CamnetError
from camnet.node import restore_node
from camnet.node.parameter_table import parameter_table_markdown
from camnet.sim.network import RunOptions, dataset_from_scenario, run_network
from camnet.transport.memory import RadioConfig

ROOT = Path(__file__).resolve().parents[2]


def _is_part(x) -> bool:
    """An object of the node's own classes that holds state (not a value: dataclasses and containers compare as
    values)."""
    return (type(x).__module__.startswith("camnet.node") and hasattr(x, "__dict__")
            and not dataclasses.is_dataclass(x) and not isinstance(x, (dict, list, set, tuple)))


def _differences(a, b, path: str, seen: set[int]) -> list[str]:
    """Every field of `a` that `b` does not have equal, recursing into the node's parts."""
    if inspect.ismethod(a) or inspect.isfunction(a):
        return []  # wiring between the parts, not state
    if isinstance(a, np.random.Generator):
        return [] if a.bit_generator.state == b.bit_generator.state else [f"{path}: random state"]
    if not _is_part(a):
        return [] if state.equal(a, b) else [path]
    if id(a) in seen:
        return []
    seen.add(id(a))
    if type(a) is not type(b):
        return [f"{path}: {type(a).__name__} against {type(b).__name__}"]
    out = []
    for k in sorted(set(vars(a)) | set(vars(b))):
        if k in getattr(a, "EPHEMERAL", ()):
            continue
        if k not in vars(a) or k not in vars(b):
            out.append(f"{path}.{k}: missing on one side")
        else:
            out += _differences(vars(a)[k], vars(b)[k], f"{path}.{k}", seen)
    return out


@pytest.fixture(scope="module")
def nodes():
    ds = dataset_from_scenario("tiny8", 0, {"wand.duration_s": 100.0})
    out = {}
    for a in ("p2p", "cluster"):
        r = run_network(ds, RunOptions(approach=a, radio=RadioConfig(range_m=6.0), settle_s=5.0))
        out[a] = r.nodes
    return out


@pytest.mark.parametrize("approach", ["p2p", "cluster"])
def test_a_restored_node_equals_the_original_in_every_field(nodes, approach):
    checked = 0
    for node in nodes[approach].values():
        twin = restore_node(json.loads(json.dumps(node.snapshot())))
        assert _differences(node, twin, approach, set()) == []
        checked += 1
    assert checked == 8


def test_the_comparison_sees_a_field_left_out_of_the_state(nodes):
    """The check above is not vacuous: state a part keeps beside its saved state is a difference."""
    node = nodes["p2p"][3]
    twin = restore_node(node.snapshot())
    node.pose.note = {"kept": "outside the state"}
    try:
        (d,) = _differences(node, twin, "p2p", set())  # (found by whichever path reaches the part first)
        assert d.endswith("pose.note: missing on one side")
        twin.pose.note = {"kept": "elsewhere"}
        (d,) = _differences(node, twin, "p2p", set())
        assert d.endswith("pose.note")
    finally:
        del node.pose.note


def test_the_parameter_page_is_generated_from_the_config():
    page = ROOT / "docs" / "node_parameters.md"
    assert page.read_text() == parameter_table_markdown(), (
        "docs/node_parameters.md is stale: python -m camnet.node.parameter_table --write docs/node_parameters.md")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom) and n.module:
            out.add(n.module)
        elif isinstance(n, ast.Import):
            out |= {a.name for a in n.names}
    return out


@pytest.mark.parametrize(("folder", "forbidden"), [
    ("camnet/node", ("camnet.sim", "camnet.daemon", "camnet.status", "camnet.transport", "camnet.drivers")),
    ("camnet/world", ("camnet.sim", "camnet.node", "camnet.daemon", "camnet.drivers")),
    ("camnet/tracking", ("camnet.sim", "camnet.node", "camnet.world", "camnet.daemon", "camnet.status",
                         "camnet.transport", "camnet.drivers")),
    ("camnet/daemon.py", ("camnet.sim",)),
    ("camnet/status.py", ("camnet.sim",)),
    ("camnet/transport", ("camnet.node", "camnet.sim", "camnet.daemon")),
])
def test_imports_point_one_way(folder, forbidden):
    """Brains know nothing of their bodies; the daemon runs only product brains (the baselines are the
    simulator's); the synthetic worlds are their own part; transports move bytes."""
    p = ROOT / folder
    files = [p] if p.is_file() else sorted(p.rglob("*.py"))
    bad = {f.relative_to(ROOT).as_posix(): sorted(m for m in _imports(f) if m.startswith(forbidden))
           for f in files}
    assert {f: m for f, m in bad.items() if m} == {}


def test_every_error_the_node_raises_on_purpose_derives_from_the_root():
    from camnet.calib.twoview import PairFailure
    from camnet.node.factor_math import FactorError
    from camnet.node.local_ba import LocalBAFailure

    for cls in (PairFailure, FactorError, LocalBAFailure):
        assert issubclass(cls, CamnetError), cls
