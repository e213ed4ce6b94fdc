"""localization.registration: frame -> georeferenced orthophoto, against independent expectations.

The orthophoto is the procedural rural texture of benchmarks/ortho_synth.py (seeded); frames are
that map seen through a known flat-ground camera homography (with a photometric change).
"""

from __future__ import annotations

import math
import pickle

import cv2
import numpy as np
import pytest

from benchmarks.ortho_synth import render_frame, synthetic_orthophoto
from localization.geometry import CameraIntrinsics, MountGeometry, R_cam_from_ned, camera_center_ned, geolocate, project
from localization.registration import (
    CameraPose,
    MapWindow,
    OrthoMap,
    Registration,
    RegStatus,
    camera_pose_from_points,
    camera_pose_from_registration,
    ground_homography,
    map_point,
    pose_point,
    pose_point_covariance,
    predict_window,
    refine_homography,
    register,
    vehicle_pose_from_camera,
)
from localization.terrain import HeightGrid, TerrainStatus, intersect_ray

K = CameraIntrinsics()
GSD = 0.3


def _apply(H, p):
    q = np.c_[p, np.ones(len(p))] @ np.asarray(H).T
    return q[:, :2] / q[:, 2:]


def _grid(w=640, h=480, n=(9, 7)):
    gx, gy = np.meshgrid(np.linspace(0, w - 1, n[0]), np.linspace(0, h - 1, n[1]))
    return np.c_[gx.ravel(), gy.ravel()]


@pytest.fixture(scope="module")
def ortho():
    """A 450 m x 450 m textured map at 0.3 m/px whose centre pixel is NE (0, 0)."""
    img = synthetic_orthophoto(np.random.default_rng(7), (1500, 1500))
    return OrthoMap(img, GSD, (749.5 * GSD, -749.5 * GSD))


# a flight-like pose: 100 m up, banked, the gimbal looking down and to the right
POS = np.array([12.0, -25.0, -100.0])
ATT = np.deg2rad([12.0, 3.0, 35.0])
GIM = np.deg2rad([80.0, 50.0])


def _frame(ortho, pos=POS, att=ATT, gim=GIM, seed=0):
    H = ortho.H_px_from_ne @ ground_homography(pos, att, gim, K)
    frame = render_frame(
        ortho.image_rgb, H, (K.width_px, K.height_px), rng=np.random.default_rng(seed), gain=0.85, offset=12.0, noise_sigma=2.0
    )
    return frame, H / H[2, 2]


# --- the map's axes ---------------------------------------------------------------------------


def test_map_axes_north_up_column_east_row_south():
    m = OrthoMap(np.zeros((10, 20, 3), np.uint8), 0.5, (100.0, -40.0))
    ne = m.ne_from_px([[0, 0], [1, 0], [0, 1], [19, 9]])
    np.testing.assert_allclose(ne, [[100.0, -40.0], [100.0, -39.5], [99.5, -40.0], [95.5, -30.5]])
    px = np.random.default_rng(0).uniform(-5, 25, (50, 2))
    np.testing.assert_allclose(m.px_from_ne(m.ne_from_px(px)), px, atol=1e-12)
    np.testing.assert_allclose(_apply(m.H_ne_from_px, px), m.ne_from_px(px), atol=1e-12)
    np.testing.assert_allclose(m.H_px_from_ne @ m.H_ne_from_px, np.eye(3), atol=1e-15)
    assert m.bounds_ne_m == (95.25, 100.25, -40.25, -30.25)
    with pytest.raises(ValueError, match="uint8"):
        OrthoMap(np.zeros((10, 20, 3)), 0.5, (0.0, 0.0))
    m.gray  # fills the derived cache, which is not pickled
    back = pickle.loads(pickle.dumps(m))
    assert back.__dict__["_cache"] == {} and not back.image_rgb.flags.writeable and back.origin_ne_m == m.origin_ne_m
    with pytest.raises(ValueError, match="gsd_m"):
        OrthoMap(np.zeros((10, 20, 3), np.uint8), 0.0, (0.0, 0.0))


def test_ground_homography_is_the_geolocation():
    pix = _grid()
    H = ground_homography(POS, ATT, GIM, K, ground_down_m=3.0)
    truth = geolocate(pix, POS, ATT, GIM, K, ground_down_m=3.0).target_ned_m[:, :2]
    np.testing.assert_allclose(_apply(H, pix), truth, atol=1e-9)


# --- registration accuracy --------------------------------------------------------------------


def test_synthetic_warp_is_recovered_to_a_tenth_of_a_pixel(ortho):
    """A window of the map warped by a known homography (rotated, scaled, mild perspective),
    registered blind (no prior): the recovered H maps a grid of frame points within 0.1 px RMS."""
    a = math.radians(25.0)
    s = 0.7  # map px per frame px: the frame is finer than the map, as from 60-120 m
    H_true = np.array([[s * math.cos(a), -s * math.sin(a), 500.0], [s * math.sin(a), s * math.cos(a), 450.0], [2e-5, -1e-5, 1.0]])
    frame = render_frame(ortho.image_rgb, H_true, (640, 480))
    reg = register(frame, ortho, MapWindow(400, 350, 600, 600))
    assert reg.status is RegStatus.OK, reg.detail
    err = _apply(reg.H_map_from_image, _grid()) - _apply(H_true, _grid())
    rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    assert rms < 0.1, rms
    assert reg.n_inliers >= 200 and reg.inlier_ratio > 0.8


def test_registration_with_the_telemetry_prior_places_the_target(ortho):
    """Telemetry 5 m and 2-3 deg off: the predicted window and the registration put the target
    pixel on its true ground point, to within the reported covariance (3 sigma) and 0.2 m."""
    frame, _ = _frame(ortho)
    target = np.array([[8.0, 40.0, 0.0]])
    px = project(target, POS, ATT, GIM, K).pixel_xy
    pos_t, att_t = POS + [4.0, -3.0, 1.5], ATT + np.deg2rad([2.0, -1.5, 3.0])
    naive = geolocate(px, pos_t, att_t, GIM, K).target_ned_m[0, :2]
    assert np.linalg.norm(naive - target[0, :2]) > 5.0  # what the GPS and attitude errors do
    pred = predict_window(ortho, pos_t, att_t, GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=math.radians(2.0), altitude_sigma_m=2.0)
    assert pred.window is not None, pred.reason
    reg = register(frame, ortho, pred.window)
    assert reg.ok, reg.detail
    mp = map_point(reg, ortho, px)
    err = mp.ne_m[0] - target[0, :2]
    assert np.linalg.norm(err) < 0.2, err
    assert err @ np.linalg.solve(mp.cov_ne_m2[0], err) < 9.0 * 2  # chi-square, 2 dof, generous
    assert mp.down_m[0] == 0.0


@pytest.fixture(scope="module")
def other_season():
    """The same place as ``ortho`` in another season: field colours, crop contrast and soil texture redrawn."""
    return synthetic_orthophoto(np.random.default_rng(7), (1500, 1500), appearance=np.random.default_rng(99))


@pytest.mark.parametrize("season", [False, True], ids=["same_day", "other_season"])
def test_dense_patches_register_across_a_change_of_season(ortho, other_season, season):
    """The dense matcher (gradient-structure patches) places the target from a frame of the map's own
    pixels and from a frame of another season (where keypoint descriptors find too few matches:
    the benchmark's figures), within its reported covariance (99.9 %) and 0.2 m (same day) or
    1.5 m (another season: 12 patches here, 1.4 map px of residual) against the telemetry's 7 m."""
    world = OrthoMap(other_season, GSD, ortho.origin_ne_m) if season else ortho
    frame, _ = _frame(world, seed=3)
    target = np.array([[8.0, 40.0, 0.0]])
    px = project(target, POS, ATT, GIM, K).pixel_xy
    pos_t, att_t = POS + [4.0, -3.0, 1.5], ATT + np.deg2rad([2.0, -1.5, 3.0])
    pred = predict_window(ortho, pos_t, att_t, GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=math.radians(2.0), altitude_sigma_m=2.0)
    reg = register(frame, ortho, pred.window, features="dense")
    assert reg.ok, reg.detail
    assert reg.n_inliers >= 10
    mp = map_point(reg, ortho, px)
    err = mp.ne_m[0] - target[0, :2]
    assert np.linalg.norm(err) < (1.5 if season else 0.2), err
    assert err @ np.linalg.solve(mp.cov_ne_m2[0], err) < 13.8  # chi-square, 2 dof, 99.9 %
    assert np.linalg.norm(geolocate(px, pos_t, att_t, GIM, K).target_ned_m[0, :2] - target[0, :2]) > 5.0


def test_a_georeferencing_offset_shows_up_as_that_offset(ortho):
    """The same pixels georeferenced (dn, de) off: the registered target is (dn, de) off the truth,
    within the registrations' own reported errors."""
    d = np.array([2.0, -1.5])
    shifted = OrthoMap(ortho.image_rgb, ortho.gsd_m, (ortho.origin_ne_m[0] + d[0], ortho.origin_ne_m[1] + d[1]))
    frame, _ = _frame(ortho, seed=1)
    target = np.array([[-5.0, 45.0, 0.0]])
    px = project(target, POS, ATT, GIM, K).pixel_xy
    pos_t, att_t = POS + [-3.0, 2.0, 0.0], ATT + np.deg2rad([-1.0, 1.0, -2.0])
    out = []
    for m in (ortho, shifted):
        pred = predict_window(m, pos_t, att_t, GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=math.radians(2.0))
        reg = register(frame, m, pred.window)
        assert reg.ok, reg.detail
        out.append(map_point(reg, m, px))
    true_map, off_map = out
    shift = off_map.ne_m[0] - true_map.ne_m[0]
    sd = np.sqrt(np.diag(true_map.cov_ne_m2[0]) + np.diag(off_map.cov_ne_m2[0]))
    assert np.all(np.abs(shift - d) < 4.0 * sd + 0.01), (shift, sd)
    assert np.all(np.abs(off_map.ne_m[0] - target[0, :2] - d) < 4.0 * np.sqrt(np.diag(off_map.cov_ne_m2[0])) + 0.02)


# --- the covariance against the closed form of least squares ----------------------------------


def _mc(fit_fn, x, y0, sigma, qs, ortho, trials, rng):
    """Monte Carlo of map_point over noisy map points: (mapped NE (T, Q, 2), reported cov (T, Q, 2, 2))."""
    ne, cov = [], []
    for _ in range(trials):
        y = y0 + rng.normal(0.0, sigma, y0.shape)
        fit = fit_fn(x, y)
        reg = Registration(RegStatus.OK, fit.H, len(x), len(x), 1.0, x, y, fit)
        mp = map_point(reg, ortho, qs)
        ne.append(mp.ne_m)
        cov.append(mp.cov_ne_m2)
    return np.array(ne), np.array(cov)


def test_affine_fit_matches_the_closed_form_of_least_squares():
    """An exact affine fit to N points with map-pixel noise sigma: per axis the mapped point's
    variance is sigma^2 (1/N + (x - xbar)^T S^-1 (x - xbar)) (S the scatter matrix), times GSD^2
    in m^2. Monte Carlo (400 trials) agrees to 10 % in std; so does map_point's reported covariance."""
    rng = np.random.default_rng(11)
    n, sigma = 60, 0.5
    x = rng.uniform([0, 0], [640, 480], (n, 2))
    H = np.array([[0.5, -0.3, 400.0], [0.3, 0.5, 300.0], [0.0, 0.0, 1.0]])
    ortho = OrthoMap(np.zeros((2, 2, 3), np.uint8), GSD, (0.0, 0.0))
    qs = np.array([x.mean(axis=0), [600.0, 60.0], [50.0, 450.0]])
    ne, cov = _mc(lambda a, b: refine_homography(a, b, affine=True), x, _apply(H, x), sigma, qs, ortho, 400, rng)
    xbar = x.mean(axis=0)
    S = (x - xbar).T @ (x - xbar)
    closed = np.array([sigma**2 * (1.0 / n + (q - xbar) @ np.linalg.solve(S, q - xbar)) for q in qs]) * GSD**2
    mc_var = ne.var(axis=0, ddof=1)  # (Q, 2): north, east
    np.testing.assert_allclose(np.sqrt(mc_var), np.sqrt(closed)[:, None] * np.ones(2), rtol=0.10)
    reported = np.stack([np.diagonal(c, axis1=-2, axis2=-1) for c in cov]).mean(axis=0)
    np.testing.assert_allclose(np.sqrt(reported), np.sqrt(mc_var), rtol=0.10)


def test_homography_fit_matches_its_linearised_least_squares_and_costs_more_than_affine():
    """An 8-parameter fit of a flight-like (projective) H: the Monte Carlo scatter of the mapped
    point matches sigma^2 g^T (G^T G)^-1 g, G the Jacobian of the mapped points w.r.t. an
    independent parametrisation (the map positions of the 4 image corners, finite differences),
    and map_point's reported covariance matches the scatter, both to 12 % in std. The projective
    terms make it larger than the affine closed form (never smaller)."""
    rng = np.random.default_rng(12)
    n, sigma = 80, 0.5
    x = rng.uniform([0, 0], [640, 480], (n, 2))
    ortho = OrthoMap(np.zeros((2, 2, 3), np.uint8), GSD, (0.0, 0.0))
    H = ortho.H_px_from_ne @ ground_homography([0.0, 0.0, -100.0], np.deg2rad([10.0, 3.0, 20.0]), np.deg2rad([70.0, 45.0]), K)
    H = H / H[2, 2]
    qs = np.array([x.mean(axis=0), [600.0, 60.0], [50.0, 450.0]])
    ne, cov = _mc(lambda a, b: refine_homography(a, b), x, _apply(H, x), sigma, qs, ortho, 400, rng)

    corners = np.array([[0.0, 0.0], [640.0, 0.0], [640.0, 480.0], [0.0, 480.0]], np.float32)
    theta0 = _apply(H, corners).ravel()

    def mapped(theta, pts):
        Hc = cv2.getPerspectiveTransform(corners, theta.reshape(4, 2).astype(np.float32))
        return _apply(Hc, pts).ravel()

    def jac(pts, eps=1e-3):
        return np.stack([(mapped(theta0 + eps * e, pts) - mapped(theta0 - eps * e, pts)) / (2 * eps) for e in np.eye(8)], axis=1)

    G = jac(x)
    C = sigma**2 * np.linalg.inv(G.T @ G)
    lin = np.array([np.diag(jac(q[None]) @ C @ jac(q[None]).T) for q in qs])  # (Q, 2) in map x, y
    lin_ne = lin[:, ::-1] * GSD**2  # map y is south (north), map x is east
    mc_var = ne.var(axis=0, ddof=1)
    np.testing.assert_allclose(np.sqrt(mc_var), np.sqrt(lin_ne), rtol=0.12)
    reported = np.stack([np.diagonal(c, axis1=-2, axis2=-1) for c in cov]).mean(axis=0)
    np.testing.assert_allclose(np.sqrt(reported), np.sqrt(mc_var), rtol=0.12)
    xbar = x.mean(axis=0)
    S = (x - xbar).T @ (x - xbar)
    affine = np.array([sigma**2 * (1.0 / n + (q - xbar) @ np.linalg.solve(S, q - xbar)) for q in qs]) * GSD**2
    assert np.all(lin_ne >= affine[:, None] * 0.999)


def test_the_target_pixel_sigma_goes_through_the_jacobian(ortho):
    """With a noise-free fit, the mapped covariance is the pixel sigma through dH(x)/dx (finite differences)."""
    x = np.random.default_rng(3).uniform([0, 0], [640, 480], (40, 2))
    H = ortho.H_px_from_ne @ ground_homography(POS, ATT, GIM, K)
    H = H / H[2, 2]
    fit = refine_homography(x, _apply(H, x), H)
    reg = Registration(RegStatus.OK, fit.H, 40, 40, 1.0, x, _apply(H, x), fit)
    p = np.array([[300.0, 200.0]])
    mp = map_point(reg, ortho, p, 0.7)
    eps = 1e-4
    J = np.stack([(_apply(H, p + [eps * e]) - _apply(H, p - [eps * e]))[0] / (2 * eps) for e in np.eye(2)], axis=1)
    cov_px = 0.49 * J @ J.T
    A = np.array([[0.0, -1.0], [1.0, 0.0]]) * GSD
    np.testing.assert_allclose(mp.cov_ne_m2[0], A @ cov_px @ A.T, rtol=1e-5, atol=1e-12)


# --- failures are statuses, never exceptions --------------------------------------------------


def test_failure_reasons(ortho):
    frame, _ = _frame(ortho)
    flat = OrthoMap(np.full((800, 800, 3), 120, np.uint8), GSD, (120.0, -120.0))
    pred = predict_window(flat, POS, ATT, GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=0.03)
    assert pred.window is not None
    for feats in ("sift", "orb"):
        for win in (pred.window, MapWindow(100, 100, 500, 500)):  # with and without the prior
            reg = register(frame, flat, win, features=feats)
            assert reg.status in (RegStatus.TOO_FEW_MATCHES, RegStatus.TOO_FEW_INLIERS), reg
            assert reg.H_map_from_image is None and not reg.ok
    assert register(frame, ortho, MapWindow(-2000, -2000, 500, 500)).status is RegStatus.WINDOW_OFF_MAP
    assert register(frame, ortho, MapWindow(1490, 0, 500, 500)).status is RegStatus.WINDOW_OFF_MAP  # 10 px left on the map
    assert register(frame, ortho, None).status is RegStatus.WINDOW_OFF_MAP
    noise = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    pred = predict_window(ortho, POS, ATT, GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=0.03)
    reg = register(noise, ortho, pred.window)
    assert reg.status in (RegStatus.TOO_FEW_MATCHES, RegStatus.TOO_FEW_INLIERS), reg
    with pytest.raises(ValueError, match="map_point needs an OK registration"):
        map_point(reg, ortho, [320, 240])
    with pytest.raises(ValueError, match="features must be one of"):
        register(frame, ortho, pred.window, features="surf")
    with pytest.raises(ValueError, match="uint8"):
        register(frame.astype(float), ortho, pred.window)


def test_predict_window_reasons(ortho):
    far = predict_window(ortho, [5000.0, 0.0, -100.0], ATT, GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=0.03)
    assert far.window is None and far.reason == "off_map"
    level = predict_window(ortho, POS, [0.0, 0.0, 0.0], [0.0, math.radians(15.0)], K, horizontal_sigma_m=3.0, attitude_sigma_rad=0.03)
    assert level.window is None and level.reason == "near_horizon"  # the top corners look 4 deg above the horizon
    nan = predict_window(ortho, [np.nan, 0.0, -100.0], ATT, GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=0.03)
    assert nan.window is None and nan.reason == "non_finite"
    with pytest.raises(ValueError, match="sigmas"):
        predict_window(ortho, POS, ATT, GIM, K, horizontal_sigma_m=-1.0, attitude_sigma_rad=0.03)


# --- the predicted window ---------------------------------------------------------------------


def test_predict_window_nadir_footprint_and_margin(ortho):
    """Nadir at altitude h: the footprint spans h W / fx east and h H / fy north (half-width
    h (W/2) / fx); the margin is k sigma_h with no attitude error and grows with both sigmas as
    k sqrt(sigma_h^2 + (sigma_att r^2 / h)^2) at the corner (r its slant range)."""
    h = 80.0
    pos, att, gim = [3.0, -4.0, -h], [0.0, 0.0, 0.0], [0.0, math.pi / 2]
    pred = predict_window(ortho, pos, att, gim, K, horizontal_sigma_m=2.0, attitude_sigma_rad=0.0, k_sigma=3.0)
    fp = pred.footprint_ne_m
    east_half = 0.5 * (fp[:, 1].max() - fp[:, 1].min())
    north_half = 0.5 * (fp[:, 0].max() - fp[:, 0].min())
    assert east_half == pytest.approx(h * (K.width_px / 2) / K.fx_px, abs=1e-9)
    assert north_half == pytest.approx(h * (K.height_px / 2) / K.fy_px, abs=1e-9)
    np.testing.assert_allclose(fp.mean(axis=0), [3.0 + 0.5 * h / K.fy_px, -4.0 - 0.5 * h / K.fx_px], atol=1e-9)  # pixel-centre offset
    assert pred.margin_m == pytest.approx(6.0)
    w = pred.window
    assert abs(w.width_px - (2 * east_half + 2 * 6.0) / GSD) <= 2.0
    assert abs(w.height_px - (2 * north_half + 2 * 6.0) / GSD) <= 2.0
    assert w.margin_px == pytest.approx(6.0 / GSD)
    # the window covers the footprint grown by the margin, in map px
    fp_px = ortho.px_from_ne(fp)
    assert w.x0_px <= fp_px[:, 0].min() - w.margin_px and w.x0_px + w.width_px >= fp_px[:, 0].max() + w.margin_px
    sizes = []
    for s_h, s_a in ((1.0, 0.0), (4.0, 0.0), (4.0, 0.01), (4.0, 0.03)):
        p = predict_window(ortho, pos, att, gim, K, horizontal_sigma_m=s_h, attitude_sigma_rad=s_a, k_sigma=3.0)
        r2 = h**2 + (h * 320.5 / K.fx_px) ** 2 + (h * 240.5 / K.fy_px) ** 2  # the farthest corner (pixel (-0.5, -0.5))
        assert p.margin_m == pytest.approx(3.0 * math.hypot(s_h, s_a * r2 / h), rel=1e-9)
        sizes.append(p.window.width_px * p.window.height_px)
    assert sizes == sorted(sizes) and sizes[0] < sizes[-1]
    np.testing.assert_allclose(
        _apply(w.H_map_from_image_prior, _grid()), ortho.px_from_ne(geolocate(_grid(), pos, att, gim, K).target_ned_m[:, :2]), atol=1e-7
    )


# --- the camera pose ---------------------------------------------------------------------------


def _pnp_case(rng, heights_m=0.0, n=120, noise_px=0.3):
    pix_true = rng.uniform([0, 0], [640, 480], (n, 2))
    pts = geolocate(pix_true, POS, ATT, GIM, K).target_ned_m
    pts[:, 2] = -heights_m * rng.uniform(-1, 1, n) if heights_m else 0.0
    pix = project(pts, POS, ATT, GIM, K).pixel_xy + rng.normal(0, noise_px, (n, 2))
    return pix, pts


@pytest.mark.parametrize("relief_m", [0.0, 15.0])
def test_pnp_recovers_the_camera_position_within_centimetres(relief_m):
    """Flat ground (IPPE) and +-15 m relief (SQPnP): exact without noise; with 0.1 px noise on 300
    points within 3 cm (a Monte Carlo of this case gives a 95th percentile of 1.6-1.9 cm)."""
    truth = camera_center_ned(POS, ATT, GIM)[0]
    pix, pts = _pnp_case(np.random.default_rng(21), relief_m, n=300, noise_px=0.0)
    assert np.linalg.norm(camera_pose_from_points(pix, pts, K).camera_ned_m - truth) < 1e-6
    pix, pts = _pnp_case(np.random.default_rng(21), relief_m, n=300, noise_px=0.1)
    pose = camera_pose_from_points(pix, pts, K)
    assert np.linalg.norm(pose.camera_ned_m - truth) < 0.03
    np.testing.assert_allclose(pose.R_cam_from_ned, R_cam_from_ned(ATT, GIM)[0], atol=3e-4)
    assert 0.08 < pose.reprojection_rms_px < 0.2  # 0.1 px per axis: ~0.14 px RMS length
    assert pose.n_points == 300


def test_vehicle_pose_from_camera_round_trip():
    mount = MountGeometry(gimbal_offset_b_m=(0.2, 0.0, 0.1), camera_offset_g_m=(0.05, 0.02, 0.0))
    cam = camera_center_ned(POS, ATT, GIM, mount)[0]
    from localization.registration import CameraPose

    pose = CameraPose(cam, R_cam_from_ned(ATT, GIM)[0], 0.0, 0)
    pos, att = vehicle_pose_from_camera(pose, GIM, mount)
    np.testing.assert_allclose(pos, POS, atol=1e-12)
    np.testing.assert_allclose(att, ATT, atol=1e-12)


def test_pose_from_a_registration_on_flat_ground_and_on_a_dem(ortho):
    frame, _ = _frame(ortho, seed=2)
    pos_t, att_t = POS + [4.0, 3.0, -2.0], ATT + np.deg2rad([1.0, 2.0, -2.0])
    pred = predict_window(ortho, pos_t, att_t, GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=math.radians(2.0), altitude_sigma_m=2.0)
    reg = register(frame, ortho, pred.window)
    assert reg.ok, reg.detail
    truth = camera_center_ned(POS, ATT, GIM)[0]
    pose = camera_pose_from_registration(reg, ortho, K)
    assert np.linalg.norm(pose.camera_ned_m - truth) < 0.3  # the GPS (5 m) and altitude errors are gone
    prior = (R_cam_from_ned(att_t, GIM)[0], pos_t)
    pose_p = camera_pose_from_registration(reg, ortho, K, prior=prior)
    assert np.linalg.norm(pose_p.camera_ned_m - truth) < 0.3
    # the same map with a flat DEM 4 m above the datum: the camera ends 4 m higher above it
    dem = HeightGrid.from_flat(ortho.bounds_ne_m, 10.0, height_m=4.0)
    lifted = OrthoMap(ortho.image_rgb, ortho.gsd_m, ortho.origin_ne_m, dem)
    pose_d = camera_pose_from_registration(reg, lifted, K)
    np.testing.assert_allclose(pose_d.camera_ned_m, pose.camera_ned_m - [0.0, 0.0, 4.0], atol=1e-6)


# --- relief: orthorectification through the DEM, PnP on it, the pose's ray met with it ------------


def _relief_case():
    """A map with smooth hills (+-12 m and a 8 % slope) and the frame a camera at POS_R sees of it,
    drawn by casting each pixel's ray onto the DEM (localization.terrain.intersect_ray; on a 80 x 60
    grid of pixels, bilinear between them: the hills are smooth), not by the registration's own
    forward projection."""
    img = synthetic_orthophoto(np.random.default_rng(7), (1500, 1500))
    n = np.linspace(-225.0, 225.0, 91)
    N, E = np.meshgrid(n, n, indexing="ij")
    dem = HeightGrid(n, n, 12.0 * np.sin(N / 40.0) * np.cos(E / 55.0) + 0.08 * E)
    o = OrthoMap(img, GSD, (749.5 * GSD, -749.5 * GSD), dem)
    R = R_cam_from_ned(ATT, GIM)[0]
    p = camera_center_ned(POS_R, ATT, GIM)[0]
    xs, ys = np.meshgrid(np.linspace(-0.5, 639.5, 81), np.linspace(-0.5, 479.5, 61))
    rays = (np.c_[xs.ravel(), ys.ravel(), np.ones(xs.size)] @ np.linalg.inv(K.C).T) @ R
    hit = intersect_ray(dem, np.broadcast_to(p, rays.shape).copy(), rays)
    assert np.all(hit.status == TerrainStatus.OK)
    coarse = o.px_from_ne(hit.point_ned_m[:, :2]).reshape(61, 81, 2)
    # pixel centre x sits at (x + 0.5) / 8 on the coarse grid (its nodes at -0.5 + 8 k)
    gx, gy = np.meshgrid((np.arange(640) + 0.5) / 8.0, (np.arange(480) + 0.5) / 8.0)
    m = np.stack(
        [cv2.remap(coarse[..., i].astype(np.float32), gx.astype(np.float32), gy.astype(np.float32), cv2.INTER_LINEAR) for i in (0, 1)]
    )
    frame = cv2.remap(img, m[0], m[1], cv2.INTER_LINEAR)
    return o, frame, p, R


POS_R = np.array([12.0, -25.0, -70.0])  # 70 m above the datum, 55-80 m above the hills in view


def test_registration_on_relief_orthorectifies_through_the_dem_and_the_pnp_pose_is_right():
    """With the telemetry off by 5 m, 2 m and 2 deg, the window of a relief map carries the
    telemetry camera; the frame is orthorectified through the DEM, and the PnP pose on the DEM's
    points comes back within 10 cm (0.055 m here), where the planar rectification (relief=False) of
    the same frame leaves 0.18 m. The registered pose's ray through the pixel of a known ground
    point meets the DEM within 10 cm of it."""
    o, frame, p, R = _relief_case()
    pos_t, att_t = POS_R + [4.0, 3.0, -2.0], ATT + np.deg2rad([1.0, 2.0, -2.0])
    errs = {}
    for relief in (True, False):
        pred = predict_window(
            o, pos_t, att_t, GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=math.radians(2.0), altitude_sigma_m=2.0, relief=relief
        )
        assert (pred.window.camera_prior is not None) == relief
        reg = register(frame, o, pred.window)
        assert reg.ok, reg.detail
        pose = camera_pose_from_registration(reg, o, K)
        errs[relief] = float(np.linalg.norm(pose.camera_ned_m - p))
        if relief:
            np.testing.assert_allclose(pose.R_cam_from_ned, R, atol=2e-3)
            pred_auto = predict_window(o, pos_t, att_t, GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=math.radians(2.0))
            assert pred_auto.window.camera_prior is not None  # the default: the DEM is not flat
            # a ground point on the DEM, its pixel by the true camera, back through the registered pose
            ne = np.array([[30.0, 10.0]])
            g = np.c_[ne, o.down_m(ne)]
            pix = project(g, POS_R, ATT, GIM, K).pixel_xy
            np.testing.assert_allclose(pose_point(CameraPose(p, R, 0.0, 0), o, pix, K), g, atol=1e-6)  # exact with the true pose
            assert np.linalg.norm(pose_point(pose, o, pix, K)[0] - g[0]) < 0.1
    assert errs[True] < 0.1
    assert errs[True] < errs[False]


def test_pose_point_on_flat_ground_is_the_geolocation():
    """Without a DEM the registered pose's ray meets the plane ground_down_m: the thesis geolocation."""
    o = OrthoMap(np.zeros((10, 10, 3), np.uint8), GSD, (0.0, 0.0))
    pose = CameraPose(camera_center_ned(POS, ATT, GIM)[0], R_cam_from_ned(ATT, GIM)[0], 0.0, 0)
    pix = _grid(n=(4, 3))
    expect = geolocate(pix, POS, ATT, GIM, K, ground_down_m=-3.0).target_ned_m
    np.testing.assert_allclose(pose_point(pose, o, pix, K, ground_down_m=-3.0), expect, atol=1e-9)


def test_dense_patch_settings_are_checked(ortho):
    with pytest.raises(ValueError, match="dense_patches"):
        register(np.zeros((48, 64, 3), np.uint8), ortho, MapWindow(0, 0, 64, 64), dense_patches=0)
    with pytest.raises(ValueError, match="dense_min_patch_px"):
        register(np.zeros((48, 64, 3), np.uint8), ortho, MapWindow(0, 0, 64, 64), dense_min_patch_px=4)


def test_the_pnp_pose_covariance_carried_along_the_ray_matches_monte_carlo():
    """pose_point_covariance (the PnP's Gauss-Newton covariance from its residuals, through the ray's
    meeting with the DEM) against the scatter of 400 PnP fits of 25 DEM points seen with 0.7 px of
    pixel noise: the predicted and the empirical (north, east) covariances agree (trace within 25 %,
    and each predicted one is of the same size as the scatter: the mean Mahalanobis distance^2 ~ 2)."""
    n = np.linspace(-225.0, 225.0, 91)
    N, E = np.meshgrid(n, n, indexing="ij")
    dem = HeightGrid(n, n, 12.0 * np.sin(N / 40.0) * np.cos(E / 55.0) + 0.08 * E)
    o = OrthoMap(np.zeros((1500, 1500, 3), np.uint8), GSD, (749.5 * GSD, -749.5 * GSD), dem)
    rng = np.random.default_rng(11)
    true_pose = CameraPose(camera_center_ned(POS_R, ATT, GIM)[0], R_cam_from_ned(ATT, GIM)[0], 0.0, 0)
    px = np.c_[rng.uniform(20.0, 620.0, 25), rng.uniform(20.0, 460.0, 25)]
    g = pose_point(true_pose, o, px, K)  # the DEM points those pixels see
    assert np.all(np.isfinite(g)) and np.ptp(g[:, 2]) > 3.0  # not coplanar
    target = np.array([[320.0, 240.0]])
    truth = pose_point(true_pose, o, target, K)[0, :2]
    hits, covs, d2 = [], [], []
    for _ in range(400):
        pose = camera_pose_from_points(px + rng.normal(0.0, 0.7, px.shape), g, K)
        hit = pose_point(pose, o, target, K)[0, :2]
        cov = pose_point_covariance(pose, o, target, K)[0]
        hits.append(hit)
        covs.append(cov)
        d2.append(float((hit - truth) @ np.linalg.solve(cov, hit - truth)))
    emp = np.cov(np.array(hits).T)
    pred = np.mean(covs, axis=0)
    assert 0.75 < np.trace(pred) / np.trace(emp) < 1.25, (pred, emp)
    assert 1.5 < np.mean(d2) < 2.6  # chi-square with 2 degrees of freedom: mean 2
    # the pixel's own noise adds its share
    with_px = pose_point_covariance(pose, o, target, K, pixel_sigma_px=1.0)[0]
    assert np.trace(with_px) > np.trace(cov)
    with pytest.raises(ValueError, match="cov_rt"):
        pose_point_covariance(CameraPose(pose.camera_ned_m, pose.R_cam_from_ned, 0.0, 0), o, target, K)


@pytest.mark.parametrize(
    "yaw_err_deg, alt_err_m, search",
    [
        (9.0, 0.0, {"dense_turn_deg": 12.0}),
        (0.0, 12.0, {"dense_scale_max": 1.23}),
        (-8.0, -10.0, {"dense_turn_deg": 12.0, "dense_scale_max": 1.23}),
    ],
    ids=["heading_9deg", "altitude_12m", "both"],
)
def test_dense_turned_and_scaled_search_registers_past_the_telemetrys_heading_and_altitude_error(
    ortho, other_season, yaw_err_deg, alt_err_m, search
):
    """A frame of another season seen with the telemetry's heading 9 deg off (the rectified frame turned
    9 deg against the map) or its altitude 12 m off of 100 m (scaled by about 12 %): the dense matcher
    as rectified finds too few matches; tried turned (``dense_turn_deg``) or scaled
    (``dense_scale_max``) it registers and places the target within 0.3 m (0.03-0.1 m here) against
    the telemetry's several metres."""
    world = OrthoMap(other_season, GSD, ortho.origin_ne_m)
    frame, _ = _frame(world, seed=3)
    target = np.array([[8.0, 40.0, 0.0]])
    px = project(target, POS, ATT, GIM, K).pixel_xy
    pos_t, att_t = POS + [4.0, -3.0, alt_err_m], ATT + np.deg2rad([1.0, -1.0, yaw_err_deg])
    pred = predict_window(ortho, pos_t, att_t, GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=math.radians(3.0), altitude_sigma_m=4.0)
    assert pred.window is not None, pred.reason
    plain = register(frame, ortho, pred.window, features="dense")
    assert plain.status is RegStatus.TOO_FEW_MATCHES, plain.detail
    reg = register(frame, ortho, pred.window, features="dense", **search)
    assert reg.ok, reg.detail
    assert reg.n_inliers >= 15
    err = map_point(reg, ortho, px).ne_m[0] - target[0, :2]
    assert np.linalg.norm(err) < 0.3, err
    assert np.linalg.norm(geolocate(px, pos_t, att_t, GIM, K).target_ned_m[0, :2] - target[0, :2]) > 3.0


def test_dense_search_hypotheses_and_their_settings():
    """The turns are 0, +-3, +-6, ... deg up to the bound; the scales 1, 1.07^-+1, ... within it."""
    from localization.registration import _scales, _turns_rad

    np.testing.assert_allclose(np.degrees(_turns_rad(12.0)), [0, 3, -3, 6, -6, 9, -9, 12, -12], atol=1e-12)
    assert _turns_rad(2.9) == (0.0,)
    np.testing.assert_allclose(_scales(1.23), [1.0, 1 / 1.07, 1.07, 1.07**-2, 1.07**2, 1.07**-3, 1.07**3], rtol=1e-12)
    assert _scales(1.0) == (1.0,)
    o = OrthoMap(np.zeros((64, 64, 3), np.uint8), GSD, (0.0, 0.0))
    for kw in ({"dense_turn_deg": -1.0}, {"dense_turn_deg": 50.0}, {"dense_scale_max": 0.9}, {"dense_candidates": 0}):
        with pytest.raises(ValueError, match="dense_turn_deg"):
            register(np.zeros((48, 64, 3), np.uint8), o, MapWindow(0, 0, 64, 64), **kw)


def test_affine_agreement_counts_the_matches_of_one_affine_map():
    """30 correspondences through a known affine map (turned 7 deg, scaled 1.1, shifted) with 0.2 px
    noise and 12 scattered outliers: 30 agree, and the map refitted to them is the known one to 0.1 px."""
    from localization.registration import _affine_agreeing

    rng = np.random.default_rng(5)
    a, s = math.radians(7.0), 1.1
    A = np.array([[s * math.cos(a), -s * math.sin(a), 40.0], [s * math.sin(a), s * math.cos(a), -25.0]])
    src = rng.uniform(0.0, 200.0, (42, 2))
    dst = src @ A[:, :2].T + A[:, 2] + rng.normal(0.0, 0.2, (42, 2))
    dst[30:] += rng.uniform(15.0, 60.0, (12, 2)) * rng.choice([-1.0, 1.0], (12, 2))
    n, A_fit = _affine_agreeing(src, dst)
    assert n == 30
    grid = _grid(200, 200, (5, 5))
    err = grid @ A_fit[:, :2].T + A_fit[:, 2] - (grid @ A[:, :2].T + A[:, 2])
    assert np.abs(err).max() < 0.1
    assert _affine_agreeing(src[:3], dst[:3]) == (0, None)


def test_predict_window_centre_margin_is_the_centre_rays():
    """Nadir at h: the frame centre's ray is (almost) vertical, so its k sigma margin is
    k sqrt(sigma_h^2 + (sigma_att h)^2) (slant h, depression 90 deg), smaller than the corners'
    k sqrt(sigma_h^2 + (sigma_att r^2 / h)^2); oblique, it is the centre ray's own formula."""
    h = 80.0
    pos, att, gim = [3.0, -4.0, -h], [0.0, 0.0, 0.0], [0.0, math.pi / 2]
    ortho_flat = OrthoMap(np.zeros((2000, 2000, 3), np.uint8), GSD, (300.0, -300.0))
    for s_h, s_a in ((2.0, 0.0), (4.0, 0.03)):
        p = predict_window(ortho_flat, pos, att, gim, K, horizontal_sigma_m=s_h, attitude_sigma_rad=s_a, k_sigma=3.0)
        assert p.window.centre_margin_px * GSD == pytest.approx(3.0 * math.hypot(s_h, s_a * h), rel=1e-5)
        assert p.window.centre_margin_px <= p.window.margin_px
    # oblique (the flight-like pose): slant r and depression d of the centre ray, by the geolocation
    p = predict_window(ortho_flat, POS, ATT, GIM, K, horizontal_sigma_m=3.0, attitude_sigma_rad=0.02, altitude_sigma_m=2.0, k_sigma=3.0)
    centre = np.array([[(K.width_px - 1) / 2.0, (K.height_px - 1) / 2.0]])
    g = geolocate(centre, POS, ATT, GIM, K).target_ned_m[0]
    c = camera_center_ned(POS, ATT, GIM)[0]
    r = float(np.linalg.norm(g - c))
    d = math.asin((g[2] - c[2]) / r)
    expect = 3.0 * math.sqrt(3.0**2 + (0.02 * r / math.sin(d)) ** 2 + (2.0 * float(np.linalg.norm(g[:2] - c[:2])) / (g[2] - c[2])) ** 2)
    assert p.window.centre_margin_px * GSD == pytest.approx(expect, rel=1e-9)
    assert p.window.centre_margin_px < 0.8 * p.window.margin_px
