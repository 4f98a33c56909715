"""PTZ model profiles (configs/ptz/*.toml): ranges and units from the manuals, zoom optics, speed bytes."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import pytest
from camnet.drivers.ptz.profiles import VersionFit, load_profile, profile_names, version_fit

from camnet.errors import ConfigError
from camnet.packaged import packaged_file


def test_required_profiles_exist():
    assert {"evi-d70", "brc-h700", "ptzoptics-g2"} <= set(profile_names())


def test_evi_d70_ranges_match_the_manual():
    p = load_profile("evi-d70")
    assert p.pan_nibbles == 4 and not p.single_speed
    assert p.pan.units_from_deg(-170.0) == -2267 and p.pan.units_from_deg(170.0) == 2267  # F725h / 08DBh
    assert p.tilt.units_from_deg(-30.0) == -400 and p.tilt.units_from_deg(90.0) == 1200  # FE70h / 04B0h
    assert p.pan.deg_from_units(100) == pytest.approx(7.5)  # "100 relative steps ... 7.5 degrees"
    assert p.zoom.hfov_deg(0) == pytest.approx(48.0)
    # pinhole prediction at 18x optical: 2 atan(tan 24° / 18) = 2.83°
    assert p.zoom.hfov_deg(0x4000) == pytest.approx(math.degrees(2 * math.atan(math.tan(math.radians(24)) / 18)))
    assert p.zoom.magnification(0x3B4B) == pytest.approx(12.0)  # the D30-mode tele anchor
    assert p.zoom.magnification(0x7AC0) == pytest.approx(18 * 12)


def test_brc_h700_is_5_nibble_single_speed_with_left_positive():
    p = load_profile("brc-h700")
    assert p.pan_nibbles == 5 and p.single_speed and p.reject_zero_speed
    assert p.pan.units_from_deg(170.0) == -35416  # +pan (camnet: right) = the F75A8h "right end"
    assert p.pan.units_from_deg(-170.0) == 0x08A58
    assert p.tilt.units_from_deg(90.0) == pytest.approx(0x493D, abs=1)


def test_ptzoptics_units_per_degree():
    p = load_profile("ptzoptics-g2")
    assert p.pan.units_from_deg(170.0) == 2448 and p.tilt.units_from_deg(-30.0) == -432
    assert p.command_spacing_s == pytest.approx(0.1) and p.inquiry_spacing_s == pytest.approx(0.15)


@pytest.mark.parametrize("name", ["evi-d70", "brc-h700", "ptzoptics-g2"])
def test_zoom_inverse_and_focal_length(name):
    z = load_profile(name).zoom
    units = list(range(z.min_units, z.max_units + 1, 257))
    f = [z.focal_px(u) for u in units]
    assert all(b >= a for a, b in itertools.pairwise(f))  # focal length grows with zoom
    for u in units[::7]:
        assert abs(z.units_for_hfov(z.hfov_deg(u)) - u) <= 2
        assert abs(z.units_for_focal_px(z.focal_px(u)) - u) <= 2
    # focal length from the HFOV: f = (w/2) / tan(hfov/2)
    assert z.focal_px(0) == pytest.approx(z.image_width_px / 2 / math.tan(math.radians(z.hfov_wide_deg) / 2))


def test_speed_bytes_round_trip_and_clamp():
    ax = load_profile("evi-d70").pan
    for b in range(ax.speed_min, ax.speed_max + 1):
        assert ax.byte_for_speed(ax.speed_for_byte(b)) == b
    assert ax.byte_for_speed(None) == ax.speed_max
    assert ax.byte_for_speed(0.001) == ax.speed_min
    assert ax.byte_for_speed(1e6) == ax.speed_max


def test_bad_profiles_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown PTZ model 'evi-d999'.*evi-d70"):
        load_profile("evi-d999")
    src = load_profile("evi-d70").source
    text = Path(src).read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("speed_max = 0x18", "speed_max = 0x19", 1))
    with pytest.raises(ConfigError, match=r"pan.*speed_deg_s needs 25 entries"):
        load_profile(bad)
    bad.write_text(text.replace("pan_nibbles = 4", "pan_nibbles = 6"))
    with pytest.raises(ConfigError, match="pan_nibbles must be 4 or 5"):
        load_profile(bad)
    bad.write_text(text.replace("[zoom]", "[zoom_typo]"))
    with pytest.raises(ConfigError, match=r"missing table \[zoom\]"):
        load_profile(bad)
    bad.write_text("name = ")
    with pytest.raises(ConfigError, match="cannot read"):
        load_profile(bad)


def test_version_fit_uses_only_ids_with_a_source():
    evi, ptzo = load_profile("evi-d70"), load_profile("ptzoptics-g2")
    # the emulator's estimated ids are no evidence: no profile is known for them
    fit = version_fit(evi, evi.vendor_id, evi.model_id, [evi, ptzo])
    assert fit.conflict is None and fit.unknown == "no profile known for vendor 0020 (Sony) model 040E"
    aver = version_fit(evi, 0x2574, 0x0001, [evi, ptzo])
    assert "vendor 2574 (AVer)" in aver.conflict and "an evi-d70 reports vendor 0001/0020 (Sony)" in aver.conflict
    assert version_fit(ptzo, 0x2574, 0x0001, [evi, ptzo]).conflict is None  # no vendor known for this profile
    brc300 = dataclasses.replace(evi, name="brc-300", known_model_ids=((0x0001, 0x040F),))
    other = version_fit(evi, 0x0001, 0x040F, [evi, brc300])
    assert other.fits == ("brc-300",) and "model 040F (BRC-300), the ids of brc-300" in other.conflict
    assert version_fit(brc300, 0x0001, 0x040F, [evi, brc300]) == VersionFit(("brc-300",), None, None)


def test_known_ids_must_be_integers(tmp_path):
    text = packaged_file("ptz", "evi-d70.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("known_vendor_ids = [0x0001, 0x0020]", "known_model_ids = [[1, 2, 3]]"))
    with pytest.raises(ConfigError, match="known_model_ids: expected a list of 2 integers"):
        load_profile(bad)
