"""``localization.orbit_weighting: angle``: samples kept in proportion to the ground speed, so that an
orbit flown in wind weighs every stretch equally (localization.wind.EqualAngleSampler)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from localization.wind import EqualAngleSampler, ground_speed_mps
from sim.config.scenario import load_scenario
from sim.loop import run_scenario
from sim.output.run_folder import samples_frame

VA, W, R = 13.0, 5.0, 50.0  # the crosswind scenario: 13 m/s air speed, 5 m/s wind, 50 m orbit


def _orbit(dt_s=0.2, orbits=6.0):
    """A cw circle of radius R about the origin flown at air speed VA in a wind of W m/s towards the
    east, sampled every dt_s: orbit angle theta (rad), air heading psi (rad), ground speed (m/s)."""
    w = np.array([0.0, W])
    th, out = 0.0, []
    while th < orbits * 2 * math.pi:
        t_hat = np.array([-math.sin(th), math.cos(th)])  # cw (bearing increasing) tangent
        # |Vg t - w| = Va with Vg > 0: Vg = w.t + sqrt(Va^2 - |w x t|^2)
        wt = float(w @ t_hat)
        vg = wt + math.sqrt(VA**2 - (W**2 - wt**2))
        air = vg * t_hat - w
        out.append((th, math.atan2(air[1], air[0]), vg))
        th += vg / R * dt_s
    return np.array(out).T


def test_ground_speed_of_the_wind_triangle():
    w = np.array([0.0, W])  # towards the east
    assert ground_speed_mps(math.pi / 2, w, VA) == pytest.approx(VA + W)  # downwind
    assert ground_speed_mps(-math.pi / 2, w, VA) == pytest.approx(VA - W)  # upwind
    assert ground_speed_mps(0.0, w, VA) == pytest.approx(math.hypot(VA, W))  # nose across the wind
    assert EqualAngleSampler.keep_ratio(-math.pi / 2, w, VA) == pytest.approx((VA - W) / (VA + W))
    assert EqualAngleSampler.keep_ratio(math.pi / 2, w, VA) == pytest.approx(1.0)
    assert EqualAngleSampler.keep_ratio(0.0, w, math.nan) == 1.0  # no airspeed: keep


def test_credit_keeps_the_expected_number_evenly():
    s = EqualAngleSampler()
    kept = [s.offer(0.25) for _ in range(400)]
    assert sum(kept) == 100
    assert all(kept[i] == (i % 4 == 3) for i in range(400))  # every fourth, not in bursts
    assert all(EqualAngleSampler().offer(1.0) for _ in range(3))


def test_kept_samples_are_uniform_in_orbit_angle_and_cancel_a_turning_error():
    th, psi, vg = _orbit(dt_s=0.05)
    s = EqualAngleSampler()
    keep = np.array([s.offer(s.keep_ratio(p, (0.0, W), VA)) for p in psi])
    bins = np.floor((th % (2 * np.pi)) / (2 * np.pi) * 12).astype(int)
    n_all = np.bincount(bins, minlength=12)
    n_kept = np.bincount(bins[keep], minlength=12)
    # every sample: density 1 / Vg, up to (VA + W) / (VA - W) = 2.25 times more upwind
    assert n_all.max() / n_all.min() > 1.8
    assert n_kept.max() / n_kept.min() < 1.06
    # the number kept is sum(Vg) / (VA + W)
    assert keep.sum() == pytest.approx(vg.sum() / (VA + W), abs=1.0)
    # A constant 3 deg heading error turns each flat-ground point about the UAV: with the target at
    # the centre the error is R * 3 deg, tangential, and turns with the orbit (a unit vector u(theta)).
    # A plain mean keeps part of it; the kept samples' mean cancels it.
    e = math.radians(3.0) * R * np.stack([-np.sin(th), np.cos(th)], axis=1)
    plain = np.linalg.norm(e.mean(axis=0))
    even = np.linalg.norm(e[keep].mean(axis=0))
    # closed form of the plain mean: |sum_i u(theta_i)| / N with density 1 / Vg, i.e.
    # R d3 |oint u / Vg dtheta| / oint 1 / Vg dtheta
    tt = np.linspace(0.0, 2 * np.pi, 20001)[:-1]
    t_hat = np.stack([-np.sin(tt), np.cos(tt)], axis=1)
    wt = W * t_hat[:, 1]
    vg_c = wt + np.sqrt(VA**2 - (W**2 - wt**2))
    closed = math.radians(3.0) * R * np.linalg.norm((t_hat / vg_c[:, None]).sum(0)) / (1 / vg_c).sum()
    assert plain == pytest.approx(closed, rel=0.03)
    assert plain > 0.45  # m (0.52): what the time-weighted average keeps of a 2.6 m turning error
    assert even < 0.03 * plain


def test_closed_loop_thinning_in_crosswind():
    kw = ["seed=1", "duration_s=75", "localization.wind=estimate"]
    res = run_scenario(load_scenario("crosswind", kw + ["localization.orbit_weighting=angle"]), render=False)
    df = samples_frame(res)
    assert "orbit_thinned" in df.columns
    assert not (df["used"] & df["orbit_thinned"]).any()
    late = df[np.isfinite(df["wind_north_mps"])]
    offered = late[late["used"] | late["orbit_thinned"]]
    # the kept fraction is mean(Vg) / (Va + |w|): between (13 - 5) / 18 and 1, here about 0.7
    frac = offered["used"].mean()
    assert 0.55 < frac < 0.85
    # kept samples are spread evenly over the orbit; all offered ones are not
    ang = np.arctan2(offered["true_uav_east_m"] - offered["true_east_m"], offered["true_uav_north_m"] - offered["true_north_m"])
    q = np.floor((ang + np.pi) / (np.pi / 2)).astype(int).clip(0, 3)
    n_all = np.bincount(q, minlength=4)
    n_kept = np.bincount(q[offered["used"].to_numpy()], minlength=4)
    assert n_all.max() / n_all.min() > 1.5
    assert n_kept.max() / n_kept.min() < 0.8 * n_all.max() / n_all.min()
    # off by default: no column, nothing thinned
    res0 = run_scenario(load_scenario("crosswind", kw + ["duration_s=30"]), render=False)
    assert "orbit_thinned" not in samples_frame(res0).columns
