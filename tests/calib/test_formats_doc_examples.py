"""The examples in docs/formats.md parse with the readers, so the page cannot drift from the code."""

from __future__ import annotations

import re
from pathlib import Path

from camnet.calib.formats import read_calibration, read_ground_truth, read_intrinsics, read_observations

DOC = Path(__file__).resolve().parents[2] / "docs" / "formats.md"


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", DOC.read_text(), re.S)


def test_doc_examples_are_readable(tmp_path):
    (csv_text,) = _blocks("csv")
    intr, calib, gt = _blocks("json")
    (tmp_path / "o.csv").write_text(csv_text)
    obs = read_observations(tmp_path / "o.csv")
    assert len(obs) == 3 and obs.camera_ids == ["0", "2", "11"]
    (tmp_path / "i.json").write_text(intr)
    assert set(read_intrinsics(tmp_path / "i.json")) == {"0", "10"}
    (tmp_path / "c.json").write_text(calib)
    c = read_calibration(tmp_path / "c.json")
    assert c.reference_camera == "0" and c.cameras["3"].covariance.shape == (6, 6)
    assert c.cameras["3"].extra["reprojection_rms_px"] == 0.5021
    (tmp_path / "g.json").write_text(gt)
    g = read_ground_truth(tmp_path / "g.json")
    assert set(g.cameras) == {"0", "1"} and g.wand_length_m == 0.5
