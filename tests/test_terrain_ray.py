"""Line of sight against a height map (localization.terrain): exactness against closed forms and
a brute-force all-triangles intersection, agreement with the simulator's terrain and with the
flat-ground geolocation, status codes, resampling and map errors."""

from __future__ import annotations

import time

import numpy as np
import pytest

from localization.geometry import CameraIntrinsics, geolocate
from localization.terrain import HeightGrid, TerrainStatus, intersect_ray


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_down_dirs(rng, n, dep_deg=(5.0, 85.0)):
    az = rng.uniform(0, 2 * np.pi, n)
    dep = np.radians(rng.uniform(*dep_deg, n))
    return np.column_stack([np.cos(dep) * np.cos(az), np.cos(dep) * np.sin(az), np.sin(dep)])


def brute_force(grid: HeightGrid, o, d):
    """First hit against every triangle (Moller-Trumbore), triangles as in sim.scene.terrain._grid_faces."""
    N, E = np.meshgrid(grid.north_m, grid.east_m, indexing="ij")
    P = np.stack([N, E, -grid.heights_m], -1)  # NED vertices
    a, b, c, dd = P[:-1, :-1].reshape(-1, 3), P[1:, :-1].reshape(-1, 3), P[:-1, 1:].reshape(-1, 3), P[1:, 1:].reshape(-1, 3)
    v0 = np.concatenate([a, a])
    v1 = np.concatenate([dd, c])
    v2 = np.concatenate([b, dd])
    e1, e2 = v1 - v0, v2 - v0
    out = np.full(len(o), np.nan)
    for k in range(len(o)):
        dk = unit(d[k])
        pv = np.cross(dk, e2)
        det = np.einsum("ij,ij->i", e1, pv)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = o[k] - v0
            uu = np.einsum("ij,ij->i", tv, pv) * inv
            qv = np.cross(tv, e1)
            vv = (qv @ dk) * inv
            tt = np.einsum("ij,ij->i", e2, qv) * inv
        eps = 1e-9
        ok = (np.abs(det) > 1e-14) & (uu >= -eps) & (vv >= -eps) & (uu + vv <= 1 + eps) & (tt > 0)
        if ok.any():
            out[k] = tt[ok].min()
    return out


def test_plane_grid_is_hit_at_the_analytic_point():
    rng = np.random.default_rng(1)
    north, east = np.linspace(-100, 100, 41), np.linspace(-50, 150, 51)
    a, bn, be = 20.0, 0.35, -0.6  # h = a + bn n + be e: steep (31 deg) one way, 0.35 the other
    H = a + bn * north[:, None] + be * east[None, :]
    g = HeightGrid(north, east, H)
    o = np.column_stack([rng.uniform(-60, 60, 300), rng.uniform(0, 100, 300), np.zeros(300)])
    o[:, 2] = -(a + bn * o[:, 0] + be * o[:, 1] + rng.uniform(10, 80, 300))
    d = random_down_dirs(rng, 300, (40.0, 90.0))
    hit = intersect_ray(g, o, d)
    # closed form: -(o_d + t d_d) = a + bn (o_n + t d_n) + be (o_e + t d_e)
    t = (-o[:, 2] - a - bn * o[:, 0] - be * o[:, 1]) / (d[:, 2] + bn * d[:, 0] + be * d[:, 1])
    p = o + t[:, None] * d
    inside = (p[:, 0] >= -100) & (p[:, 0] <= 100) & (p[:, 1] >= -50) & (p[:, 1] <= 150)
    assert inside.sum() > 200
    np.testing.assert_array_equal(hit.status[inside], TerrainStatus.OK)
    np.testing.assert_allclose(hit.point_ned_m[inside], p[inside], atol=1e-9)
    np.testing.assert_allclose(hit.range_m[inside], t[inside], atol=1e-9)
    assert np.all(hit.status[~inside] == TerrainStatus.LEFT_MAP)
    assert np.all(np.isnan(hit.point_ned_m[~inside]))


def ridge_grid(rng, n=14, m=12):
    """Gentle random ground with one row of high vertices: a ridge one vertex wide (6 m at its base)."""
    north, east = 3.0 * np.arange(n), -10.0 + 3.0 * np.arange(m)
    H = rng.uniform(0.0, 2.0, (n, m))
    H[7, :] = 30.0
    return HeightGrid(north, east, H)


def test_thin_ridge_is_hit_where_coarse_sampling_passes_it():
    g = ridge_grid(np.random.default_rng(0))
    # heading north, 1 m below the crest when over it, descending 1 in 100
    n_crest, slope = 21.0, 0.01
    o = np.array([0.5, 4.0, -(29.0 + slope * (n_crest - 0.5))])
    d = unit([1.0, 0.0, slope])
    hit = intersect_ray(g, o, d)
    assert hit.status[0] == TerrainStatus.OK
    # the south face of the ridge in cell row 6 is h = h6 + (30 - h6) u along this column; the ray
    # meets it 0.1 m before the crest (the ground there is ~30 (1 - x / 3))
    assert 20.85 < hit.point_ned_m[0, 0] < 21.0
    np.testing.assert_allclose(hit.range_m[0], brute_force(g, o[None], d[None])[0], atol=1e-9)
    # a sampled march at 1 m steps along the ray never sees it under the terrain before the ridge
    t = np.arange(0.0, 30.0, 1.0)
    p = o + t[:, None] * d
    assert np.all(-p[:, 2] > g.height_m(p[:, 0], p[:, 1]))


def test_first_hit_matches_brute_force_on_random_rays():
    rng = np.random.default_rng(5)
    g = ridge_grid(rng, 30, 31)
    H = g.heights_m.copy()
    H[:, 20] = 25.0  # and a ridge running north
    g = HeightGrid(g.north_m, g.east_m, H)
    n0, n1, e0, e1 = g.bounds_ne_m
    m = 400
    o = np.column_stack([rng.uniform(n0, n1, m), rng.uniform(e0, e1, m), -rng.uniform(31.0, 50.0, m)])
    d = random_down_dirs(rng, m, (15.0, 89.0))
    d[300:] = random_down_dirs(rng, 100, (0.5, 10.0))  # grazing the ridges' crests
    o[300:, 2] = -rng.uniform(24.0, 32.0, 100)
    # some rays along grid lines, through vertices and along cell diagonals, and vertical
    o[:40, 1] = e0 + 3.0 * rng.integers(0, 31, 40)  # origin on an east grid line ...
    d[:20, 1] = 0.0  # ... heading due north or south along it
    d[20:40, 0] = 0.0  # or across the lines
    o[40:80, :2] = np.column_stack([n0 + 3.0 * rng.integers(0, 30, 40), e0 + 3.0 * rng.integers(0, 31, 40)])  # vertex
    d[40:80, :2] = np.sign(rng.normal(size=(40, 1))) * np.array([[1.0, 1.0]]) * np.cos(np.radians(20))  # diagonal
    d[80:100, :2] = 0.0  # straight down
    d[80:100, 2] = 1.0
    hit = intersect_ray(g, o, d)
    ref = brute_force(g, o, d)
    p_ref = o + ref[:, None] * unit(d)
    in_map = np.isfinite(ref)
    assert in_map.sum() > 200 and in_map[300:].sum() > 20 and in_map[:100].sum() > 50
    np.testing.assert_array_equal(hit.status[in_map], TerrainStatus.OK)
    np.testing.assert_allclose(hit.range_m[in_map], ref[in_map], atol=1e-9)
    np.testing.assert_allclose(hit.point_ned_m[in_map], p_ref[in_map], atol=1e-9)
    # the brute force finds nothing only for rays that leave the map first
    assert np.all(hit.status[~in_map] == TerrainStatus.LEFT_MAP)
    assert np.all(hit.status[80:100] == TerrainStatus.OK)
    # each hit lies on the surface
    pt = hit.point_ned_m[in_map]
    np.testing.assert_allclose(-pt[:, 2], g.height_m(pt[:, 0], pt[:, 1]), atol=1e-9)


def test_flat_grid_matches_flat_ground_geolocation():
    rng = np.random.default_rng(2)
    m = 200
    ground_alt = 12.0
    g = HeightGrid.from_flat((-600.0, 600.0, -600.0, 600.0), 10.0, height_m=ground_alt)
    pix = np.column_stack([rng.uniform(0, 639, m), rng.uniform(0, 479, m)])
    pos = np.column_stack([rng.uniform(-200, 200, (m, 2)), -rng.uniform(60, 150, m)])
    att = np.column_stack([rng.normal(0, 0.3, m), rng.normal(0, 0.1, m), rng.uniform(-np.pi, np.pi, m)])
    gim = np.column_stack([rng.uniform(-np.pi, np.pi, m), np.radians(rng.uniform(50, 90, m))])
    geo = geolocate(pix, pos, att, gim, CameraIntrinsics(), ground_down_m=-ground_alt)
    hit = intersect_ray(g, geo.camera_ned_m, geo.unscaled_ned_m - geo.camera_ned_m)
    p = geo.target_ned_m
    inside = geo.valid & (np.abs(p[:, 0]) <= 600) & (np.abs(p[:, 1]) <= 600)
    assert inside.sum() > 150
    np.testing.assert_array_equal(hit.status[inside], TerrainStatus.OK)
    np.testing.assert_allclose(hit.point_ned_m[inside], p[inside], atol=1e-9)
    # geolocate's sky rays are sky rays here too
    sky = geo.status == 2
    assert np.all(hit.status[sky & geo.valid] != TerrainStatus.OK)


def test_status_codes():
    rng = np.random.default_rng(3)
    H = rng.uniform(0, 20, (11, 21))
    H[:, -3:] = 1.0  # low ground by the east edge
    g = HeightGrid(np.arange(0, 101, 10.0), np.arange(0, 201, 10.0), H)
    o = np.array(
        [
            [50.0, 100.0, -50.0],  # down: OK
            [50.0, 100.0, -50.0],  # up: SKY
            [50.0, 100.0, -50.0],  # level, above every vertex: SKY
            [50.0, 100.0, -50.0],  # shallow, leaves the map before coming down: LEFT_MAP
            [50.0, 100.0, 5.0],  # 5 m under the datum, under the terrain: ORIGIN_BELOW
            [-5.0, 100.0, -50.0],  # off the map: LEFT_MAP, even if it would come onto it
            [50.0, 100.0, np.nan],  # NON_FINITE
            [50.0, 100.0, -50.0],  # zero direction: NON_FINITE
            [50.0, 195.0, -3.0],  # climbing gently from within the relief, out of the map: LEFT_MAP
        ]
    )
    d = np.array(
        [
            [0.1, 0.2, 1.0],
            [0.1, 0.2, -1.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.05],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0],
            [0.0, 1.0, -0.01],
        ]
    )
    hit = intersect_ray(g, o, d)
    S = TerrainStatus
    assert list(hit.status) == [S.OK, S.SKY, S.SKY, S.LEFT_MAP, S.ORIGIN_BELOW, S.LEFT_MAP, S.NON_FINITE, S.NON_FINITE, S.LEFT_MAP]
    assert hit.status.dtype == np.int8
    assert np.isfinite(hit.point_ned_m[0]).all() and np.isnan(hit.point_ned_m[1:]).all()
    assert np.isnan(hit.range_m[1:]).all()
    # a single (3,) ray gives one row; an origin exactly on the surface is ORIGIN_BELOW
    one = intersect_ray(g, [50.0, 100.0, -float(g.height_m(50.0, 100.0))], [0, 0, 1.0])
    assert len(one) == 1 and one.status[0] == S.ORIGIN_BELOW
    with pytest.raises(ValueError, match="dir_ned"):
        intersect_ray(g, o, np.ones((9, 2)))


def test_height_grid_matches_the_simulator_terrain():
    from sim.scene import load_scene

    scene = load_scene("hilly")
    t = scene.terrain
    g = HeightGrid(t.north_m, t.east_m, t.heights_m)
    rng = np.random.default_rng(4)
    n0, n1, e0, e1 = t.bounds_ne_m
    n, e = rng.uniform(n0, n1, 1000), rng.uniform(e0, e1, 1000)
    np.testing.assert_allclose(g.height_m(n, e), scene.height_m(n, e), atol=1e-9)
    # points exactly on the diagonals and vertices, and the clamp outside
    i, j = rng.integers(0, 256, 50), rng.integers(0, 256, 50)
    f = rng.uniform(0, 1, 50)
    nd, ed = t.north_m[i] + f * t.cell_m[0], t.east_m[j] + f * t.cell_m[1]
    np.testing.assert_allclose(g.height_m(nd, ed), scene.height_m(nd, ed), atol=1e-9)
    out_n, out_e = rng.uniform(-600, 600, 500), rng.uniform(-600, 600, 500)
    outside = (np.abs(out_n) > 400) | (np.abs(out_e) > 400)
    assert np.isnan(g.height_m(out_n, out_e)[outside]).all()
    np.testing.assert_allclose(g.height_m(out_n, out_e, clamp=True), scene.height_m(out_n, out_e), atol=1e-9)
    # and rays hit the scene's surface
    o = np.column_stack([rng.uniform(-300, 300, (50, 2)), np.full(50, -120.0)])
    hit = intersect_ray(g, o, random_down_dirs(rng, 50, (30, 90)))
    p = hit.point_ned_m[hit.valid]
    assert len(p) > 40
    np.testing.assert_allclose(-p[:, 2], scene.height_m(p[:, 0], p[:, 1]), atol=1e-9)


def test_resampled():
    rng = np.random.default_rng(6)
    north, east = -40.0 + 2.5 * np.arange(33), 10.0 + 2.5 * np.arange(25)
    g = HeightGrid(north, east, rng.uniform(0, 30, (33, 25)))
    same = g.resampled(2.5)
    np.testing.assert_array_equal(same.north_m, g.north_m)
    np.testing.assert_array_equal(same.east_m, g.east_m)
    np.testing.assert_array_equal(same.heights_m, g.heights_m)
    coarse = g.resampled(5.0)  # every other vertex
    np.testing.assert_array_equal(coarse.heights_m, g.heights_m[::2, ::2])
    assert coarse.cell_m == (5.0, 5.0)
    fine = g.resampled((1.25, 0.5))  # finer: the same surface, more vertices
    Nf, Ef = np.meshgrid(fine.north_m, fine.east_m, indexing="ij")
    np.testing.assert_allclose(fine.heights_m, g.height_m(Nf, Ef), atol=1e-12)
    odd = g.resampled(7.0)  # stays inside the original extent
    assert odd.north_m[-1] <= north[-1] and north[-1] - odd.north_m[-1] < 7.0
    assert odd.shape == (12, 9)
    with pytest.raises(ValueError, match="exceeds the map's extent"):
        g.resampled(100.0)


def test_with_height_error():
    g = HeightGrid.from_flat((0.0, 600.0, 0.0, 600.0), 3.0, height_m=5.0)
    a = g.with_height_error(np.random.default_rng(9), sigma_m=2.0, bias_m=-1.5)
    b = g.with_height_error(np.random.default_rng(9), sigma_m=2.0, bias_m=-1.5)
    c = g.with_height_error(np.random.default_rng(10), sigma_m=2.0, bias_m=-1.5)
    np.testing.assert_array_equal(a.heights_m, b.heights_m)
    assert not np.array_equal(a.heights_m, c.heights_m)
    err = a.heights_m - 5.0
    assert err.mean() == pytest.approx(-1.5, abs=0.02)
    assert err.std() == pytest.approx(2.0, rel=0.01)
    # white: neighbours uncorrelated
    z = (err - err.mean()) / err.std()
    assert abs(np.mean(z[1:, :] * z[:-1, :])) < 0.02
    # correlated: neighbour correlation exp(-d^2 / (4 c^2)) for lag d, still the requested std
    corr = g.with_height_error(np.random.default_rng(9), sigma_m=2.0, correlation_m=15.0)
    e2 = corr.heights_m - 5.0
    assert e2.std() == pytest.approx(2.0, rel=0.01) and abs(e2.mean()) < 1e-9
    z2 = e2 / e2.std()
    for lag in (2, 5, 10):
        r = np.mean(z2[lag:, :] * z2[:-lag, :])
        assert r == pytest.approx(np.exp(-((3.0 * lag) ** 2) / (4 * 15.0**2)), abs=0.08)
    with pytest.raises(ValueError, match="sigma_m"):
        g.with_height_error(np.random.default_rng(0), sigma_m=-1.0)


def test_grid_validation():
    with pytest.raises(ValueError, match="strictly increasing"):
        HeightGrid([0.0, 2.0, 1.0], [0.0, 1.0], np.zeros((3, 2)))
    with pytest.raises(ValueError, match="regular"):
        HeightGrid([0.0, 1.0, 3.0], [0.0, 1.0], np.zeros((3, 2)))
    with pytest.raises(ValueError, match="heights_m must be"):
        HeightGrid([0.0, 1.0, 2.0], [0.0, 1.0], np.zeros((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        HeightGrid([0.0, 1.0], [0.0, 1.0], [[0.0, np.nan], [0.0, 0.0]])


def test_cost_per_ray_on_a_300_grid():
    rng = np.random.default_rng(8)
    axis = 3.0 * np.arange(300)
    H = np.cumsum(np.cumsum(rng.normal(0, 1, (300, 300)), 0), 1) * 0.05
    g = HeightGrid(axis, axis, H - H.min())
    m = 300
    o = np.column_stack([rng.uniform(150, 750, (m, 2)), np.full(m, -(np.ptp(H) + 80.0))])
    d = random_down_dirs(rng, m, (10, 80))
    t0 = time.perf_counter()
    hit = intersect_ray(g, o, d)
    per_ray = (time.perf_counter() - t0) / m
    assert hit.valid.mean() > 0.8
    assert per_ray < 2e-3  # measured ~0.1 ms on the shared 2-core box; generous for load
