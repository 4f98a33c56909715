"""docs/clustering.md stays in step with the code: the diagram and table are the generated ones, and the
parameter and message tables list every key/default and every type id/size."""

from __future__ import annotations

import dataclasses
import pathlib
import re

from camnet.node.cluster_messages import ALL_MESSAGES, HEADER_BYTES
from camnet.node.clustering import (
    TRANSITIONS,
    ClusterParams,
    _main,
    generated_sections,
    render_doc,
    transition_diagram,
)

DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "clustering.md"


def test_generated_sections_of_the_doc_are_current():
    text = DOC.read_text(encoding="utf-8")
    assert render_doc(text) == text, "run: python -m camnet.node.clustering --write docs/clustering.md"
    for body in generated_sections().values():
        assert body in text


def test_diagram_has_one_edge_per_table_row():
    edges = [ln for ln in transition_diagram().splitlines() if "-->" in ln and "[*]" not in ln]
    assert len(edges) == len(TRANSITIONS)
    for row, edge in zip(TRANSITIONS, edges, strict=True):
        assert edge.strip().startswith(f"{row.state.value} --> {row.next.value}: {row.event.value}")


def test_overview_has_one_edge_per_pair_of_different_states():
    edges = [ln.split(":")[0].strip() for ln in transition_diagram(compact=True).splitlines()
             if "-->" in ln and "[*]" not in ln]
    pairs = {f"{r.state.value} --> {r.next.value}" for r in TRANSITIONS if r.next is not r.state}
    assert sorted(edges) == sorted(pairs)


def test_every_parameter_and_default_is_documented():
    text = DOC.read_text(encoding="utf-8")
    for f in dataclasses.fields(ClusterParams):
        m = re.search(rf"^\| `{f.name}` \| ([^|]+) \|", text, re.M)
        assert m, f"{f.name} missing from the parameter table"
        assert float(m.group(1)) == float(f.default), f.name


def test_every_message_is_documented_with_its_type_id_and_size():
    text = DOC.read_text(encoding="utf-8")
    for cls in ALL_MESSAGES:
        m = re.search(rf"^\| 0x{cls.TYPE_ID:02X} \| `{cls.NAME}` \|.*\| ([^|]+) \|$", text, re.M)
        assert m, f"{cls.NAME} missing from the message table"
        fixed = HEADER_BYTES + cls._BODY.size + (4 if cls.NAME in ("HANDOFF", "MERGE") else 0)
        assert m.group(1).strip().split()[0] == str(fixed), cls.NAME


def test_the_module_entry_point_rewrites_a_stale_doc(tmp_path, capsys):
    stale = tmp_path / "doc.md"
    text = DOC.read_text(encoding="utf-8")
    stale.write_text(text.replace("idle --> candidate", "idle --> nowhere"), encoding="utf-8")
    assert _main(["--write", str(stale)]) == 0
    assert stale.read_text(encoding="utf-8") == text
    assert _main([]) == 0
    assert capsys.readouterr().out == transition_diagram()
