"""The calibration brain's status: each camera's reprojection residual (the own sightings in its last
neighbourhood adjustment) and, in the cluster approach, each member's head; both on simulated networks of tiny8
(8 cameras, a 0.8 m wand for 60 s), held against the simulator's pixel noise and its camera positions."""

from __future__ import annotations

import numpy as np
import pytest

from camnet.sim.network import Observer, RunOptions, dataset_from_scenario, run_network
from camnet.status import member_head
from camnet.transport.memory import RadioConfig

RANGE_M = 6.0
WAND_S = 60.0


class Statuses(Observer):
    """Every node's status at every metrics sample (10 s)."""

    def __init__(self) -> None:
        self.samples: list[tuple[float, dict]] = []

    def sampled(self, t_s: float, nodes: dict) -> None:
        self.samples.append((t_s, {i: n.status() for i, n in nodes.items()}))


def _run(approach: str, sigma_px: float):
    ds = dataset_from_scenario("tiny8", 0, {"wand.duration_s": WAND_S, "noise.sigma_px": sigma_px})
    obs = Statuses()
    r = run_network(ds, RunOptions(approach=approach, radio=RadioConfig(range_m=RANGE_M), settle_s=5.0),
                    observer=obs)
    return ds, r, obs


@pytest.fixture(scope="module")
def p2p_residuals() -> dict[float, dict[int, dict]]:
    out = {}
    for sigma in (0.5, 2.0):
        _, r, _ = _run("p2p", sigma)
        assert all(n.status().cluster_heads == {} for n in r.nodes.values())  # p2p has no clusters
        out[sigma] = {i: n.status().residual for i, n in r.nodes.items() if n.status().residual is not None}
    return out


def test_the_residual_is_the_own_sightings_rms_and_follows_the_pixel_noise(p2p_residuals):
    for sigma, res in p2p_residuals.items():
        assert len(res) >= 4, f"σ {sigma}: residuals from {sorted(res)} only"
        # p2p's highest ids own no edge: they fit the wands at their edges as they are, for the residual alone
        assert not res[7]["taken"] and res[1]["taken"]
        for i, r in res.items():
            # the adjustment fits each frame's wand (5 parameters), and the neighbours' poses where the node owns
            # edges, to the views, so the own rows keep less than σ
            assert 0.4 * sigma < r["rms_px"] < sigma, (sigma, i, r)
            assert r["sightings"] >= 100 and r["outliers"] <= 0.01 * r["sightings"]  # no outliers simulated
            assert r["neighbours"] >= 1 and 0.0 < r["t_s"] <= WAND_S + 5.0 and isinstance(r["taken"], bool)
    # four times the noise, four times the residual (the same world and wand: the same frames)
    common = sorted(set(p2p_residuals[0.5]) & set(p2p_residuals[2.0]))
    assert common
    ratio = np.mean([p2p_residuals[2.0][i]["rms_px"] / p2p_residuals[0.5][i]["rms_px"] for i in common])
    assert ratio == pytest.approx(4.0, rel=0.15)


def test_a_cluster_members_head_is_a_camera_in_radio_range_that_heads_that_wand():
    ds, r, obs = _run("cluster", 0.5)
    pos = {i: np.asarray(ds.truth.cameras[c].t_world_camera) for i, c in enumerate(ds.camera_ids)}
    members = agreed = heads = 0
    for _, sts in obs.samples:
        for i, st in sts.items():
            for wand, h in st.cluster_heads.items():
                if h == i:
                    heads += 1
                    assert st.role == "cluster head" and member_head(i, st.cluster_heads) is None
                    continue
                members += 1
                assert st.role == "cluster member" and member_head(i, st.cluster_heads) == h
                assert np.linalg.norm(pos[i] - pos[h]) <= RANGE_M  # it hears its head: one hop
                agreed += sts[h].cluster_heads.get(wand) == h
    assert heads >= 3 and members >= 3, (heads, members)
    # at the same instant the head says it heads that wand (a member hears a head's stepping down a beacon late)
    assert agreed >= 0.9 * members, (agreed, members)
    for i, n in r.nodes.items():  # after the wand and the settling time every cluster has dissolved
        st = n.status()
        assert st.cluster_heads == {} and member_head(i, st.cluster_heads) is None
    # a head's residual comes from the adjustments of the frames it collected (its members' are from theirs as head)
    res = [n.status().residual for n in r.nodes.values() if n.status().residual is not None]
    assert res and all(0.25 < v["rms_px"] < 0.5 for v in res), res
