"""Feature digests: the wire round trip and its fixed length, the k-d tree selection, the PCA compression, bad bytes,
and `camnet graph digest`. Images are synthetic dead-leaves textures (tests/vision/textured_pair.py)."""

from __future__ import annotations

import struct
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet import wire
from camnet.errors import InputError, WireError
from camnet.vision.digest import (
    DigestOptions,
    FeatureDigestMsg,
    ImageFeatures,
    build_digest,
    extract_features,
    kd_cells,
    kd_select,
    pca_basis,
)

sys.path.insert(0, str(Path(__file__).parent))
from textured_pair import dead_leaves


@pytest.fixture(scope="module")
def features() -> ImageFeatures:
    return extract_features(dead_leaves(240, 320, seed=7))  # ≈ 800 features


def _same(a: FeatureDigestMsg, b: FeatureDigestMsg) -> bool:
    fields = ("mean_u8", "basis_scale", "basis_i8", "coeff_scale", "coeff_i8", "xy_code")
    return (a.sender, a.width_px, a.height_px, a.n_detected) == (b.sender, b.width_px, b.height_px, b.n_detected) \
        and all(np.array_equal(getattr(a, f), getattr(b, f)) for f in fields)


# ---- wire round trip and length ------------------------------------------------------------------------------
@pytest.mark.parametrize(("m", "k"), [(256, 24), (50, 32), (100, 16), (200, 8)])  # K = 128: the PCA test
def test_digest_round_trips_at_its_fixed_length(features, m, k):
    msg = build_digest(features, DigestOptions(n_features=m, n_dims=k, n_cells=8), sender=41)
    data = wire.encode(msg)
    L = 143 + 132 * k + m * (k + 4)  # docs/vision_graph.md: header 15, v̄ 128, Q 128K + 2K, p MK + 2K, (x, y) 4M
    assert len(data) == L
    assert msg.size_bits == wire.size_bits(msg) == 8 * L
    assert msg.n_features == m and msg.n_dims == k and len(features) > m
    back = wire.decode(data)
    assert isinstance(back, FeatureDigestMsg) and _same(back, msg)
    assert wire.encode(back) == data
    # positions survive to the pixel code's 1/32 px, and they are the selected features' own
    idx, _ = kd_select(features, m, 8)
    assert np.abs(back.xy_px - features.xy_px[idx]).max() <= 1 / 32 + 1e-9


def test_same_image_same_digest(features):
    a = wire.encode(build_digest(features))
    b = wire.encode(build_digest(extract_features(dead_leaves(240, 320, seed=7))))
    assert a == b


# ---- the k-d tree selection ------------------------------------------------------------------------------------
def _synthetic_features(n: int, seed: int, w: int = 640, h: int = 480) -> ImageFeatures:
    """Random positions whose strength grows towards the left edge: the M strongest alone would all lie there."""
    rng = np.random.default_rng(seed)
    xy = np.column_stack([rng.uniform(0, w - 1, n), rng.uniform(0, h - 1, n)])
    strength = (w - xy[:, 0]) ** 4 * rng.uniform(0.9, 1.1, n)
    return ImageFeatures(xy, rng.uniform(0, 100, (n, 128)).astype(np.float32), strength, np.full(n, 4.0), w, h)


@pytest.mark.parametrize("c", [16, 12, 5])
def test_kd_cells_split_the_points_evenly(c):
    xy = _synthetic_features(1000, 1).xy_px
    counts = np.bincount(kd_cells(xy, c), minlength=c)
    assert len(counts) == c and counts.max() - counts.min() <= 1


def test_kd_select_keeps_the_strongest_per_cell_and_spreads_over_the_image():
    f = _synthetic_features(2000, 2)
    m, c = 256, 16
    idx, cell = kd_select(f, m, c)
    assert len(idx) == m == len(set(idx.tolist()))
    labels = kd_cells(f.xy_px, c)
    for k in range(c):  # ⌊M/c⌋ = 16 per cell, and they are that cell's 16 strongest
        members = np.flatnonzero(labels == k)
        strongest = members[np.argsort(-f.strength[members])[: m // c]]
        assert set(strongest.tolist()) <= set(idx.tolist())
        assert np.sum(cell == k) == m // c
    # every cell of a 4×4 grid over the image holds selected features; the M strongest alone leave most empty
    def grid_counts(sel):
        g = (np.floor(f.xy_px[sel, 0] / 160) * 4 + np.floor(f.xy_px[sel, 1] / 120)).astype(int)
        return np.bincount(g, minlength=16)
    assert grid_counts(idx).min() >= 4
    assert (grid_counts(np.argsort(-f.strength)[:m]) == 0).sum() >= 8


def test_kd_select_tops_up_to_exactly_m_and_skips_orientation_twins():
    f = _synthetic_features(300, 3)
    # every position twice (SIFT's second orientation), the twin slightly weaker
    twin = ImageFeatures(np.vstack([f.xy_px, f.xy_px]), np.vstack([f.descriptors, f.descriptors]),
                         np.concatenate([f.strength, 0.5 * f.strength]), np.concatenate([f.size_px] * 2), 640, 480)
    idx, _ = kd_select(twin, 100, 16)  # 16 × ⌊100/16⌋ = 96, topped up by 4
    assert len(idx) == 100 and (idx < 300).all()
    idx, _ = kd_select(twin, 400, 16)  # more slots than distinct positions: all 300, once each
    assert sorted(idx.tolist()) == list(range(300))


# ---- PCA -------------------------------------------------------------------------------------------------------
def test_pca_reconstruction_of_the_selected_features(features):
    idx, _ = kd_select(features, 256, 16)
    v = features.descriptors[idx].astype(np.float64)
    mean, Q128 = pca_basis(features.descriptors, 128)
    assert np.allclose(Q128.T @ Q128, np.eye(128), atol=1e-9)
    spread = np.linalg.norm(v - mean, axis=1).mean()
    errs = {}
    for k in (8, 24, 128):
        data = wire.encode(build_digest(features, DigestOptions(n_features=256, n_dims=k)))
        assert len(data) == 143 + 132 * k + 256 * (k + 4)
        msg = wire.decode(data)
        decoded = np.linalg.norm(msg.descriptors() - v, axis=1).mean()
        Q = Q128[:, :k]
        exact = np.linalg.norm((v - mean) @ Q @ Q.T + mean - v, axis=1).mean()  # float PCA, no quantisation
        assert decoded <= exact + 0.015 * spread  # quantisation adds < 1.5 % of a descriptor's distance from v̄
        # the PCA basis beats a random one of the same size by far
        R, _ = np.linalg.qr(np.random.default_rng(k).standard_normal((128, k)))
        assert exact < 0.8 * np.linalg.norm((v - mean) @ R @ R.T + mean - v, axis=1).mean() or k == 128
        errs[k] = decoded
    assert errs[8] > errs[24] > errs[128]
    assert errs[128] < 0.02 * spread  # all components: only quantisation is left
    assert errs[24] < 0.7 * spread


# ---- bad input -------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_bytes(features) -> bytes:
    return wire.encode(build_digest(features, DigestOptions(n_features=20, n_dims=4, n_cells=4)))


def test_bad_bytes_give_wire_error(small_bytes):
    head = struct.Struct("<HHHIHB")
    body = small_bytes[2:]
    sender, w, h, n_det, m, k = head.unpack_from(body)
    bad = [
        small_bytes[:-1],  # truncated
        small_bytes + b"\0",  # trailing byte
        small_bytes[:2] + head.pack(sender, w, h, n_det, m, 0) + body[head.size:],  # K = 0
        small_bytes[:2] + head.pack(sender, w, h, n_det, m, 200) + body[head.size:],  # K > 128
        small_bytes[:2] + head.pack(sender, w, h, n_det, m + 1, k) + body[head.size:],  # M disagrees with length
        small_bytes[:2] + head.pack(sender, w, h, m - 1, m, k) + body[head.size:],  # more features than detected
        small_bytes[:2] + body[:head.size + 128] + np.float16(np.inf).tobytes() + body[head.size + 130:],  # inf
        small_bytes[:2] + body[:head.size + 128] + np.float16(-1).tobytes() + body[head.size + 130:],  # scale < 0
        small_bytes[:2] + body[:3],
    ]
    for b in bad:
        with pytest.raises(WireError):
            wire.decode(b)


def _decode_or_wire_error(data: bytes) -> None:
    try:
        msg = wire.decode(data)
    except WireError:
        return
    if isinstance(msg, FeatureDigestMsg):  # what decodes encodes back to the same bytes
        assert wire.encode(msg) == data


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400))
def test_random_digest_bodies_decode_or_raise_wire_error(body):
    _decode_or_wire_error(bytes((wire.WIRE_VERSION, FeatureDigestMsg.TYPE_ID)) + body)
    _decode_or_wire_error(body)


@settings(max_examples=100, deadline=None)
@given(st.data())
def test_corrupted_digests_decode_or_raise_wire_error(small_bytes, data):
    b = bytearray(small_bytes)
    for _ in range(data.draw(st.integers(1, 8))):
        b[data.draw(st.integers(0, len(b) - 1))] = data.draw(st.integers(0, 255))
    _decode_or_wire_error(bytes(b))


def test_bad_options_and_images_are_input_errors():
    with pytest.raises(InputError, match="n_dims"):
        DigestOptions(n_dims=0)
    with pytest.raises(InputError, match="n_cells"):
        DigestOptions(n_features=10, n_cells=11)
    with pytest.raises(InputError, match="8-bit"):
        extract_features(np.zeros((48, 64), np.float32))
    with pytest.raises(InputError, match="larger than"):
        extract_features(np.zeros((100, 4100), np.uint8))


def test_a_blank_image_gives_an_empty_digest():
    msg = wire.decode(wire.encode(build_digest(extract_features(np.full((120, 160), 90, np.uint8)))))
    k = DigestOptions().n_dims
    assert msg.n_features == 0 and msg.n_detected == 0 and msg.size_bits == 8 * (143 + 132 * k)


# ---- camnet graph digest ---------------------------------------------------------------------------------------
def test_graph_digest_command(cli, tmp_path):
    from camnet import cli_graph

    d = DigestOptions()
    cli_defaults = (cli_graph.DEFAULT_FEATURES, cli_graph.DEFAULT_DIMS, cli_graph.DEFAULT_CELLS)
    assert cli_defaults == (d.n_features, d.n_dims, d.n_cells)
    img = tmp_path / "cam3.png"
    cv2.imwrite(str(img), dead_leaves(180, 240, seed=3))
    code, out, err = cli(["graph", "digest", str(img), "-o", str(tmp_path / "c.digest"), "--features", "100",
                          "--dims", "16", "--cells", "8", "--sender", "3"])
    assert code == 0, err
    data = (tmp_path / "c.digest").read_bytes()
    assert len(data) == 143 + 132 * 16 + 100 * 20 and f"{len(data)} bytes" in out and "100 of" in out
    msg = wire.decode(data)
    assert (msg.sender, msg.n_features, msg.n_dims, msg.width_px, msg.height_px) == (3, 100, 16, 240, 180)
    code, out, _ = cli(["graph", "digest", str(img)])  # default output beside the image
    assert code == 0 and (tmp_path / "cam3.digest").is_file()


def test_graph_digest_explains_a_missing_or_unreadable_image(cli, tmp_path):
    code, _, err = cli(["graph", "digest", str(tmp_path / "nope.png")])
    assert code == 2 and "does not exist" in err and "Traceback" not in err
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    code, _, err = cli(["graph", "digest", str(junk)])
    assert code == 2 and "cannot read" in err
    m = DigestOptions().n_features
    code, _, err = cli(["graph", "digest", str(junk), "--cells", str(m + 1)])
    assert code == 2 and f"--cells must be in 1..{m}, found {m + 1}" in err
    code, out, _ = cli(["graph", "--help"])
    assert code == 0 and "digest" in out
