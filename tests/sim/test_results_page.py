"""scripts/results.py rewrites only the sections it is asked for: the others stay as the page has them, byte for
byte, and a rewritten section says its command and the commits of its stored runs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PAGE = """# Measured results

Intro.

## The 10 m target: the optimum of what one-hop nodes own

kept optimum table, | a | b |

## Daemons on a LAN without a neighbour list

an old lan table

## Scale

kept scale table
"""


def test_render_rewrites_only_the_sections_asked_for(tmp_path):
    page = tmp_path / "results.md"
    page.write_text(PAGE)
    subprocess.run([sys.executable, str(ROOT / "scripts" / "results.py"), "--render", "--only", "lan",
                    "--write", str(page), "--out", str(tmp_path / "out")], check=True, cwd=ROOT, timeout=120,
                   capture_output=True)
    text = page.read_text()
    assert "## The 10 m target: the optimum of what one-hop nodes own\n\nkept optimum table, | a | b |\n" in text
    assert "## Scale\n\nkept scale table\n" in text
    assert "an old lan table" not in text
    lan = text.split("## Daemons on a LAN without a neighbour list\n\n", 1)[1]
    assert lan.startswith("`.venv/bin/python scripts/results.py --jobs 1 --only lan` (")
    # sections the page did not have are written in full, in the page's order
    assert text.index("## The 10 m target") < text.index("## Accuracy, bits and memory") < text.index("## Scale")
