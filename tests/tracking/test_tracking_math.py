"""The tracking layer's numerics against independent computations: the discretised motion model against the matrix
exponential, the pixel Jacobian against finite differences, the in-view probability against sampling, the
information update against the covariance-form Kalman filter, the consensus filter against the centralised one,
and the camera-setting search against the value it maximises."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from camnet.errors import ConfigError
from camnet.sim.track import consensus_against_central
from camnet.tracking.control import (
    PtzLimits,
    SearchParams,
    TimeBudget,
    alignment_weights,
    best_response,
    biased_order,
    optimise_settings,
)
from camnet.tracking.filters import (
    ConsensusShare,
    Gaussian,
    InfoPair,
    consensus_estimate,
    consensus_round,
    consensus_start,
    information_update,
    link_weight,
    pixel_information,
)
from camnet.tracking.motion import ConstantVelocity
from camnet.tracking.value import Target, ValueModel, ValueParams, in_view_probability
from camnet.tracking.views import PtzSetting
from camnet.world.rooms import ucr3_cameras, waypoint_walk

WIDE = PtzSetting(0.0, np.radians(-30.0), 600.0)
LIMITS = PtzLimits((-np.pi / 2, np.pi / 2), (np.radians(-80.0), 0.0), (250.0, 2500.0))


def test_discrete_motion_model_is_the_exact_discretisation():
    """Van Loan's method: expm of [[-F, GQGᵀ], [0, Fᵀ]]·T holds Φ and Q_d."""
    q, T = 0.7, 0.4
    F = np.zeros((4, 4))
    F[0, 2] = F[1, 3] = 1.0
    GQG = np.diag([0.0, 0.0, q, q])
    E = expm(np.block([[-F, GQG], [np.zeros((4, 4)), F.T]]) * T)
    Phi = E[4:, 4:].T
    m = ConstantVelocity(q)
    assert np.allclose(m.phi(T), Phi)
    assert np.allclose(m.q(T), Phi @ E[:4, 4:], atol=1e-14)


def test_pixel_jacobian_matches_finite_differences_and_information_grows_with_focal_squared():
    cam = ucr3_cameras(sigma_px=3.0, target_height_m=0.9)[1]
    x = np.array([4.0, 5.0, 0.5, -0.2])
    proj = cam.project(WIDE, x[None])
    assert proj.in_front[0] and proj.camera.in_image(proj.uv_px)[0]
    d = 1e-6
    for a in range(4):
        xp = x.copy()
        xp[a] += d
        fd = (cam.project(WIDE, xp[None]).uv_px[0] - proj.uv_px[0]) / d
        assert np.allclose(proj.H[0][:, a], fd, rtol=1e-5, atol=1e-6)
    zoomed = PtzSetting(WIDE.pan_rad, WIDE.tilt_rad, 2 * WIDE.zoom)
    info_wide = cam.information(proj)[0]
    info_zoom = cam.information(cam.project(zoomed, x[None]))[0]
    assert np.allclose(info_zoom, 4 * info_wide)


def test_in_view_probability_matches_sampling_of_the_predicted_position():
    cam = ucr3_cameras()[0]
    rng = np.random.default_rng(3)
    for x_xy, sd in (((6.0, 7.0), 0.3), ((9.5, 8.0), 0.8), ((2.0, 9.0), 0.5)):
        P = np.diag([sd**2, sd**2, 0.1, 0.1])
        x = np.array([*x_xy, 0.0, 0.0])
        p = in_view_probability(cam.project(WIDE, x[None]), P[None])[0]
        samples = x[:2] + rng.normal(0, sd, (20000, 2))
        sp = cam.project(WIDE, np.column_stack([samples, np.zeros((20000, 2))]))
        frac = np.mean(sp.in_front & sp.camera.in_image(sp.uv_px))
        assert p == pytest.approx(frac, abs=0.04), (x_xy, sd)


def test_information_update_is_the_kalman_filter_for_a_linear_measurement():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(4, 4))
    prior = Gaussian(rng.normal(size=4), A @ A.T + np.eye(4))
    H = rng.normal(size=(2, 4))
    R = np.diag([0.5, 2.0])
    z = rng.normal(size=2)
    post = information_update(prior, InfoPair(H.T @ np.linalg.solve(R, z), H.T @ np.linalg.solve(R, H)))
    K = prior.P @ H.T @ np.linalg.inv(H @ prior.P @ H.T + R)
    assert np.allclose(post.x, prior.x + K @ (z - H @ prior.x))
    assert np.allclose(post.P, (np.eye(4) - K @ H) @ prior.P)


def test_pixel_information_of_a_camera_pointing_elsewhere_is_the_same_pair_as_a_first_order_model():
    """The pseudo-measurement makes (u, U) exact to first order: updating at x_lin with z = h(x_true) moves the
    estimate to x_true when x_lin is already close and the prior is flat."""
    cams = ucr3_cameras(sigma_px=1.0)
    x_true = np.array([6.0, 6.5, 0.0, 0.0])
    x_lin = x_true + np.array([0.01, -0.01, 0.0, 0.0])
    info = InfoPair.zero()
    for cam in cams:
        z = cam.project(WIDE, x_true[None]).uv_px[0]
        info = info + pixel_information(cam, WIDE, z, x_lin)
    post = information_update(Gaussian(x_lin, np.diag([1e6, 1e6, 1.0, 1.0])), info)
    assert np.allclose(post.x[:2], x_true[:2], atol=1e-4)


def test_consensus_on_a_line_of_cameras_approaches_the_centralised_filter_with_naive_nodes():
    """One image: only the end camera sees the target; after enough rounds every node, the naive ones
    included, holds the centralised posterior."""
    cams = ucr3_cameras()
    x = np.array([10.0, 7.0, 0.0, 0.0])
    prior = Gaussian(x + np.array([0.3, -0.2, 0.0, 0.0]), np.diag([1.0, 1.0, 0.5, 0.5]))
    own = [InfoPair.zero(), InfoPair.zero(), pixel_information(cams[2], WIDE, cams[2].project(WIDE, x[None]).uv_px[0],
                                                                prior.x)]
    central = information_update(prior, own[2])
    neighbours = {0: [1], 1: [0, 2], 2: [1]}  # a line; only node 2 sees it
    shares = [consensus_start(prior, own[i], 3) for i in range(3)]
    for _ in range(200):
        shares = [consensus_round(shares[i], [shares[j] for j in neighbours[i]], 0.4) for i in range(3)]
    for s in shares:
        est = consensus_estimate(s, 3)
        assert np.allclose(est.x, central.x, atol=1e-6)
        assert np.allclose(est.P, central.P, rtol=1e-6)


def test_link_weights_keep_the_consensus_of_ten_cameras_that_all_hear_each_other_stable():
    """Ten nodes on a complete graph (degree 9): the step 0.3 on every link makes a node's steps sum to 2.7 and
    the rounds diverge; the links' Metropolis cap (1/10) converges to the average, each node's own value kept
    in the sum (the rounds preserve it)."""
    rng = np.random.default_rng(0)
    shares = [ConsensusShare(rng.normal(size=4), np.diag(rng.uniform(1, 2, 4))) for _ in range(10)]
    mean_v = np.mean([s.v for s in shares], axis=0)

    def run(step):
        out = list(shares)
        for _ in range(30):
            out = [consensus_round(out[i], [out[j] for j in range(10) if j != i], step(9, 9)) for i in range(10)]
        return out

    assert np.abs(run(lambda a, b: 0.3)[0].v).max() > 1e6
    for s in run(lambda a, b: [link_weight(0.3, a, b)] * 9):
        assert np.allclose(s.v, mean_v, atol=1e-9)
    assert link_weight(0.3, 2, 1) == 0.3 and link_weight(0.3, 9, 2) == pytest.approx(0.1)


def test_consensus_tracker_stays_within_the_centralised_error_on_a_walk_with_losses():
    """A walking target over 120 images, 20 % of the consensus messages lost: the nodes' position RMSE within
    1.2× the centralised filter's on the same measurements (the issue's bound)."""
    rng = np.random.default_rng(5)
    truth = waypoint_walk(rng, 120, 1.0)
    rmse_n, rmse_c, _ = consensus_against_central(
        ucr3_cameras(sigma_px=4.0), WIDE, {0: [1, 2], 1: [0], 2: [0]}, truth, truth[0] + [0.5, -0.5, 0.0, 0.0],
        np.diag([4.0, 4.0, 1.0, 1.0]), ConstantVelocity(0.5), rng, rounds=10, epsilon=0.3, loss=0.2)
    assert rmse_c < 0.3  # the cameras do track it
    assert rmse_n <= 1.2 * rmse_c


def _scene(weights=(1.0, 1.0, 1.0, 1.0, 1.0), sd_m=1.2):
    pos = [(2.5, 6.5), (4.2, 6.2), (3.5, 8.5), (3.0, 9.5), (7.0, 3.0)]  # the paper's scene 4
    P = np.diag([sd_m**2, sd_m**2, 0.25, 0.25])
    return [Target(Gaussian(np.array([x, y, 0.0, 0.0]), P), w) for (x, y), w in zip(pos, weights, strict=True)]


def test_gate_switches_on_at_the_tracking_specification():
    m = ValueModel(ucr3_cameras(), _scene(), ValueParams(P_bar_m=0.5, gate_steepness_m2=5.0))
    assert m.gate(4.0 - 2.0) < 0.01 and m.gate(4.0 + 2.0) > 0.99 and m.gate(4.0) == pytest.approx(0.5)
    assert m.gate(1e9) == pytest.approx(1.0) and m.gate(-1e9) == pytest.approx(0.0)


def test_best_response_never_lowers_the_value_and_the_turns_stop_at_an_optimum():
    cams = ucr3_cameras()
    m = ValueModel(cams, _scene(), ValueParams())
    settings = [WIDE] * 3
    terms = [m.term(i, s) for i, s in enumerate(settings)]
    v0 = m.value(terms)
    _, t1, v1, n, *_ = best_response(m, 0, settings, terms, LIMITS, SearchParams())
    assert v1 >= v0 and n > 10
    assert v1 == pytest.approx(m.value([t1, *terms[1:]]))
    res = optimise_settings(m, settings, [LIMITS] * 3, SearchParams(max_turns=40), np.random.default_rng(1))
    assert res.stopped == "optimum" and res.value >= v1
    # every camera at the optimum is its own best response (no single-parameter move improves V)
    final = [m.term(i, s) for i, s in enumerate(res.settings)]
    for i in range(3):
        *_, v, _, moved, _ = best_response(m, i, res.settings, final, LIMITS, SearchParams())
        assert not moved and res.value <= v <= res.value * (1 + 1e-3)


def test_the_turns_respect_the_time_budget_of_an_injected_clock():
    m = _TimedModel(ucr3_cameras(), _scene(), ValueParams())
    v0 = m.value([m.term(i, WIDE) for i in range(3)])
    free = optimise_settings(m, [WIDE] * 3, [LIMITS] * 3, SearchParams(max_turns=9), np.random.default_rng(0))
    took_s, m.now_s = m.now_s, 0.0
    res = optimise_settings(m, [WIDE] * 3, [LIMITS] * 3, SearchParams(max_turns=9), np.random.default_rng(0),
                            clock=lambda: m.now_s, deadline_s=0.4 * took_s)
    assert free.stopped != "deadline" and res.stopped == "deadline" and 1 < res.turns < free.turns
    assert m.now_s <= 0.4 * took_s and res.order == free.order[:res.turns]
    assert v0 < res.value <= free.value


class _TimedModel(ValueModel):
    """The value model on a processor of known speed: each evaluation of V advances ``now_s`` by ``point_s``, a
    batch of settings by ``batch_s`` a setting (the clock a test drives in place of the processor's)."""

    def __init__(self, *a, point_s: float = 1e-3, batch_s: float = 5e-5, **kw) -> None:
        super().__init__(*a, **kw)
        self.now_s, self.point_s, self.batch_s = 0.0, point_s, batch_s

    def value(self, terms):
        self.now_s += self.point_s
        return super().value(terms)

    def values_many(self, others, cand):
        self.now_s += self.batch_s * len(cand.p_view)
        return super().values_many(others, cand)


def test_a_turn_ends_by_the_deadline_with_the_best_setting_it_found():
    m = _TimedModel(ucr3_cameras(), _scene(), ValueParams())
    settings = [WIDE] * 3
    terms = [m.term(i, s) for i, s in enumerate(settings)]
    v0 = m.value(terms)
    full = best_response(m, 1, settings, terms, LIMITS, SearchParams())
    m.now_s, spent = 0.0, {}
    same = best_response(m, 1, settings, terms, LIMITS, SearchParams(), TimeBudget(lambda: m.now_s, 1e9, spent))
    took_s = m.now_s  # the whole turn, unhurried
    assert not full.cut and not same.cut and same.setting == full.setting and same.value == full.value
    assert full.value > v0 * 1.01  # the turn has something to find
    for frac in (0.2, 0.5, 0.8):  # with the per-setting times of that turn, as a node has them from its last
        m.now_s = 0.0
        r = best_response(m, 1, settings, terms, LIMITS, SearchParams(),
                          TimeBudget(lambda: m.now_s, frac * took_s, dict(spent)))
        assert r.cut and m.now_s <= frac * took_s * (1 + 1e-9)
        assert v0 <= r.value <= full.value and r.value == pytest.approx(m.value([terms[0], r.term, terms[2]]))
    m.now_s = 0.0
    late = best_response(m, 1, settings, terms, LIMITS, SearchParams(), TimeBudget(lambda: m.now_s, 0.0, spent))
    assert late.cut and late.setting == WIDE and late.value == pytest.approx(v0)


def test_ordering_favours_the_camera_that_sees_the_worst_target_across_its_weak_direction():
    """One target at (6, 9) whose prior is sharp along x and poor along y, seen only by camera 0 (south, its image
    rows along x); cameras 1 and 2 (west and east, zoomed in on the middle) do not see it, but their image rows
    run across its weak direction: they get the turn."""
    cams = ucr3_cameras()
    prior = Gaussian(np.array([6.0, 9.0, 0.0, 0.0]), np.diag([0.01, 4.0, 0.25, 0.25]))
    m = ValueModel(cams, [Target(prior)], ValueParams())
    tele = PtzSetting(0.0, np.radians(-30.0), 2500.0)
    settings = [WIDE, tele, tele]
    terms = [m.term(i, s) for i, s in enumerate(settings)]
    assert terms[0].p_view[0] > 0.9 and terms[1].p_view[0] < 0.01 and terms[2].p_view[0] < 0.01
    beta = alignment_weights(m, terms, settings, exclude=None)
    assert beta.sum() == pytest.approx(1.0)
    assert beta[0] < 0.05 and beta[1] > 0.45 and beta[2] > 0.45
    rng = np.random.default_rng(0)
    picks = [biased_order(m, terms, settings, 1, rng) for _ in range(50)]
    assert 1 not in picks and picks.count(2) > 40


def test_the_alignment_is_eq_23_with_n1_as_the_paper_has_it():
    """α_l = |N₁ₕ · m₂| with N₁ = R [z, 0, −x]ᵀ (Eq. 11), which is r₂ × d (the camera's image-down axis crossed
    with the ray to the target, in the world): its length is the target's distance across r₂, not 1. β over the
    cameras but the last is α normalised (Eq. 24)."""
    cams = ucr3_cameras()
    prior = Gaussian(np.array([3.0, 8.0, 0.0, 0.0]), np.diag([0.3, 2.0, 0.25, 0.25]))
    m = ValueModel(cams, [Target(prior)], ValueParams())
    settings = [PtzSetting(0.2, np.radians(-40.0), 600.0), WIDE, PtzSetting(-0.3, np.radians(-25.0), 900.0)]
    terms = [m.term(i, s) for i, s in enumerate(settings)]
    J = m.posterior_information(terms)[0][:2, :2]
    m2 = np.linalg.eigh(J)[1][:, 0]
    alpha = []
    for cam, s in zip(cams, settings, strict=True):
        T = cam.model.T_world_cam(s.pan_rad, s.tilt_rad)
        d = cam.points(prior.x)[0] - T[:3, 3]
        alpha.append(abs(np.cross(T[:3, 1], d)[:2] @ m2))
    alpha = np.array(alpha)
    assert np.allclose(alignment_weights(m, terms, settings, exclude=None), alpha / alpha.sum())
    beta = alignment_weights(m, terms, settings, exclude=1)
    assert beta[1] == 0.0 and np.allclose(beta[[0, 2]], alpha[[0, 2]] / alpha[[0, 2]].sum())


def test_size_proportional_noise_makes_zoom_buy_no_tracking_information_beyond_its_floor():
    """σ² = σ₀² + (κ r)²: with σ₀ = 0 the information of an image is 1/(κ·size)² whatever the zoom and distance;
    with a floor, zooming in raises it towards that bound."""
    x = np.array([[6.0, 5.0, 0.0, 0.0], [6.0, 9.0, 0.0, 0.0]])  # straight ahead of camera 0, near and far
    pure = ucr3_cameras(sigma_px=0.0, size_fraction=0.1)[0]
    floor = ucr3_cameras(sigma_px=4.0, size_fraction=0.1)[0]
    bound = 1.0 / (0.1 * pure.target_size_m) ** 2
    for f in (400.0, 800.0, 1600.0):
        s = PtzSetting(0.0, np.radians(-30.0), f)
        info = pure.information(pure.project(s, x))
        # across the line of sight (the image row) the information is the bound: H's row scales with f/depth as
        # the target's size in pixels does
        assert np.allclose(info[:, 0, 0], bound, rtol=1e-9) and np.all(info[:, 1, 1] < bound)
    wide, tele = (floor.information(floor.project(PtzSetting(0.0, np.radians(-30.0), f), x))[:, :2, :2]
                  for f in (400.0, 1600.0))
    assert np.all(np.trace(tele, axis1=1, axis2=2) > np.trace(wide, axis1=1, axis2=2))


def test_many_settings_project_as_each_one_does():
    cam = ucr3_cameras(sigma_px=2.0, target_height_m=0.9)[2]
    x = np.array([[6.0, 7.0, 0.0, 0.0], [9.5, 3.0, 0.0, 0.0], [1.0, 11.0, 0.0, 0.0]])
    rng = np.random.default_rng(0)
    pans, tilts, zooms = rng.uniform(-1.2, 1.2, 7), rng.uniform(-1.3, 0.0, 7), rng.uniform(250.0, 2500.0, 7)
    many = cam.project_many(pans, tilts, zooms, x)
    for s in range(7):
        one = cam.project(PtzSetting(pans[s], tilts[s], zooms[s]), x)
        front = one.in_front
        assert np.array_equal(many.in_front[s], front)
        assert np.allclose(many.uv_px[s][front], one.uv_px[front]) and np.allclose(many.H[s][front], one.H[front])
        assert np.allclose(many.depth_m[s], one.depth_m)


def test_a_grid_of_poses_times_zooms_projects_as_each_setting_does():
    """Pan and tilt of shape (T, 1) against zoom (1, Z): the settings in C order, each pose projected once."""
    cam = ucr3_cameras(sigma_px=2.0, target_height_m=0.9)[1]
    x = np.array([[6.0, 7.0, 0.0, 0.0], [9.5, 3.0, 0.0, 0.0], [1.0, 11.0, 0.0, 0.0]])
    tilts, zooms = np.linspace(-1.3, 0.0, 4), np.geomspace(250.0, 2500.0, 3)
    many = cam.project_many(0.4, tilts[:, None], zooms[None, :], x)
    assert many.H.shape == (12, 3, 2, 4) and not many.H[..., 2:].any()
    for s, (t, z) in enumerate((t, z) for t in tilts for z in zooms):
        one = cam.project(PtzSetting(0.4, t, z), x)
        front = one.in_front
        assert np.array_equal(many.in_front[s], front) and many.focal_px[s] == pytest.approx(one.camera.fx)
        assert np.allclose(many.uv_px[s][front], one.uv_px[front]) and np.allclose(many.H[s][front], one.H[front])


@pytest.mark.parametrize(("imaging", "saturation_sd_m"), [("information", 0.0), ("pixels", 0.0), ("pixels", 0.2)])
def test_the_value_of_many_candidate_settings_is_each_one_s_value(imaging, saturation_sd_m):
    cams = ucr3_cameras(sigma_px=2.0, size_fraction=0.2)
    m = ValueModel(cams, _scene((1.0, 2.0, 1.0, 1.0, 5.0)), ValueParams(imaging=imaging,
                                                                         saturation_sd_m=saturation_sd_m))
    others = [m.term(0, WIDE), m.term(2, PtzSetting(0.3, -0.5, 900.0))]
    rng = np.random.default_rng(1)
    pans, tilts, zooms = rng.uniform(-1.5, 1.5, 9), rng.uniform(-1.3, 0.0, 9), rng.uniform(250.0, 2500.0, 9)
    many = m.values_many(others, m.terms_many(1, pans, tilts, zooms))
    one = [m.value([*others, m.term(1, PtzSetting(p, t, z))]) for p, t, z in zip(pans, tilts, zooms, strict=True)]
    assert np.allclose(many, one, rtol=1e-10)


def test_a_parameter_left_out_of_the_search_keeps_its_value():
    m = ValueModel(ucr3_cameras(), _scene(), ValueParams())
    settings = [WIDE] * 3
    terms = [m.term(i, s) for i, s in enumerate(settings)]
    s, *_ = best_response(m, 1, settings, terms, LIMITS, SearchParams(optimise=("pan_rad", "zoom")))
    assert s.tilt_rad == WIDE.tilt_rad


def test_the_tracking_term_is_the_information_where_it_is_small_and_saturates_where_a_target_needs_no_more():
    U_T = np.array([0.0, 0.5, 1.0, 25.0, 100.0, 1e4])
    linear = ValueModel(ucr3_cameras(), _scene(), ValueParams(saturation_sd_m=0.0))
    assert np.array_equal(linear.tracking_term(U_T), U_T)
    m = ValueModel(ucr3_cameras(), _scene(), ValueParams(saturation_sd_m=0.2))  # saturates at 1/0.2² = 25
    t = m.tracking_term(U_T)
    assert np.all(np.diff(t) > 0) and t[0] == 0.0 and t[-1] == pytest.approx(25.0)
    assert t[2] == pytest.approx(1.0, rel=0.03) and t[3] == pytest.approx(25.0 * (1 - np.exp(-1.0)))
    with pytest.raises(ConfigError, match="saturation_sd_m"):
        ValueParams(saturation_sd_m=-1.0)


def _best_of_starts(model, starts: int, seed: int):
    rng = np.random.default_rng(seed)
    limits = [LIMITS] * 3
    runs = [optimise_settings(model, [PtzSetting(rng.uniform(*lim.pan_rad), rng.uniform(*lim.tilt_rad),
                                                 rng.uniform(*lim.zoom)) for lim in limits], limits,
                              SearchParams(), rng) for _ in range(starts)]
    best = max(runs, key=lambda r: r.value)
    terms = [model.term(i, s) for i, s in enumerate(best.settings)]
    largest_px = np.max([t.pixels * (t.p_view > 0.5) for t in terms], axis=0)
    J = model.posterior_information(terms)
    worst_sd_m = max(float(np.sqrt(np.linalg.eigvalsh(np.linalg.inv(j[:2, :2])).max())) for j in J)
    return largest_px, worst_sd_m


def test_the_weights_decide_which_target_gets_the_high_resolution_view():
    """The paper's weights experiment (Sec. VI-C, Figs. 3-4) on its scene 4: with w = [1, 1, 1, 1, 10] a camera
    images target 5 within the pixels band (r̄_px ± σ_r_px), with w = [2, 2, 2, 2, 1] the bunch of targets 1-4
    gets the close views instead; every target stays well under P̄ in both."""
    cams = ucr3_cameras(sigma_px=2.0, size_fraction=0.1)
    params = ValueParams()
    band = params.r_bar_px - params.sigma_r_px
    px5, sd5 = _best_of_starts(ValueModel(cams, _scene((1.0, 1.0, 1.0, 1.0, 10.0)), params), 3, 0)
    px_bunch, sd_bunch = _best_of_starts(ValueModel(cams, _scene((2.0, 2.0, 2.0, 2.0, 1.0)), params), 3, 0)
    assert px5[4] >= band and np.all(px5[:4] < band)
    assert px_bunch[4] < band and np.sum(px_bunch[:4] >= band) >= 3
    assert sd5 < 0.5 * params.P_bar_m and sd_bunch < 0.5 * params.P_bar_m


def test_the_floor_footprint_is_where_the_frame_s_border_meets_the_floor():
    cam = ucr3_cameras(sigma_px=2.0, target_height_m=0.9)[0]
    s = PtzSetting(0.2, np.radians(-40.0), 700.0)
    poly = cam.floor_footprint(s, per_side=8)
    assert poly.shape == (33, 2) and np.array_equal(poly[0], poly[-1])
    proj = cam.project(s, poly[:-1])
    uv = proj.uv_px
    w, h = proj.camera.width, proj.camera.height
    on_border = (np.isclose(uv[:, 0], 0.0, atol=1e-6) | np.isclose(uv[:, 0], w, atol=1e-6)
                 | np.isclose(uv[:, 1], 0.0, atol=1e-6) | np.isclose(uv[:, 1], h, atol=1e-6))
    assert np.all(proj.in_front) and np.all(on_border)
    # a frame whose top edge is above the horizon ends at far_m
    level = cam.floor_footprint(PtzSetting(0.0, 0.0, 300.0), far_m=30.0)
    c = cam.model.T_world_base[:3, 3]
    assert np.max(np.linalg.norm(level - c[:2], axis=1)) <= 30.0 + 1e-9
    assert np.isclose(np.max(np.linalg.norm(level - c[:2], axis=1)), 30.0, atol=1.0)
