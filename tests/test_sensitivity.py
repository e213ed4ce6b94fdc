"""Chapter 4 reproduction: Table 4.3 partials, Gamma (eq. 4.3), Monte Carlo vs linearisation, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from localization.sensitivity import (
    SOURCE_NAMES,
    Nominal,
    Uncertainty,
    gamma,
    gaussian_radius_quantile,
    jacobian,
    linearised_r95,
    monte_carlo,
    nominal_target,
    partials,
)
from sim.cli import main as cli_main

# Thesis Table 4.3 (slope, SP), typed in from the thesis text independently of the library's copy.
TABLE_4_3 = {
    "gimbal_az": (1.2, 1.1),
    "gimbal_el": (2.0, 1.7),
    "roll": (2.0, 1.7),
    "pitch": (1.1, 1.1),
    "yaw": (0.8, 0.8),
    "north": (1.0, 1.0),
    "east": (1.0, 1.0),
    "altitude": (0.8, 0.8),
    "pixel_x": (0.2, 0.15),
    "pixel_y": (0.16, 0.19),
}


@pytest.fixture(scope="module")
def parts():
    return {p.name: p for p in partials()}


@pytest.fixture(scope="module")
def mc():
    return monte_carlo(samples=100_000, seed=1)


def test_defaults_are_tables_4_1_and_4_2():
    n = Nominal()
    assert (n.gimbal_az_deg, n.gimbal_el_deg, n.roll_deg, n.pitch_deg, n.yaw_deg) == (90, 30, 20, 5, 0)
    assert (n.north_m, n.east_m, n.altitude_m, n.pixel_x, n.pixel_y, n.focal_px) == (0, 0, 60, 320, 240, 500)
    np.testing.assert_array_equal(Uncertainty().vector(), [0.5, 0.5, 5, 5, 5, 5, 5, 8, 5, 5])


def test_nominal_target_is_the_image_centre_ray_on_the_ground():
    # Closed form: optical axis in NED is R_v^b^T R_b^g^T e_x; with az = 90 it is the body's
    # right-wing axis tipped 30 deg down, then rolled 20 deg and pitched 5 deg.
    p, lam = nominal_target()
    el, phi, th = np.deg2rad([30.0, 20.0, 5.0])
    a_b = np.array([0.0, np.cos(el), np.sin(el)])  # optical axis in body axes (az = 90)
    # R_v^b^T for yaw = 0: body -> NED
    Rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
    Ry = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    a_n = Ry @ Rx @ a_b
    t = 60.0 / a_n[2]
    np.testing.assert_allclose(p, t * a_n[:2], rtol=1e-12)
    assert lam == pytest.approx(t, rel=1e-12)
    assert p == pytest.approx([5.249, 50.538], abs=1e-3)


@pytest.mark.parametrize("name", SOURCE_NAMES)
def test_each_partial_is_within_15_percent_of_table_4_3(parts, name):
    thesis_slope, thesis_sp = TABLE_4_3[name]
    p = parts[name]
    dev = min(abs(p.slope / thesis_slope - 1), abs(p.sp / thesis_sp - 1))
    assert dev <= 0.15, f"{name}: slope {p.slope:.3f} (thesis {thesis_slope}), sp {p.sp:.3f} (thesis {thesis_sp})"
    assert p.unit == {"north": "m/m", "east": "m/m", "altitude": "m/m", "pixel_x": "m/pixel", "pixel_y": "m/pixel"}.get(name, "m/deg")


def test_partials_match_closed_forms(parts):
    # Position errors translate the estimate one to one.
    assert parts["north"].slope == pytest.approx(1.0, abs=1e-9)
    assert parts["east"].sp == pytest.approx(1.0, abs=1e-9)
    # Flat ground: the estimate scales with altitude about the UAV, so dF/dh = |p_target - p_uav| / h.
    p, _ = nominal_target()
    assert parts["altitude"].sp == pytest.approx(np.hypot(*p) / 60.0, rel=1e-9)
    # Yaw rotates the estimate about the UAV: dF/dpsi = range * pi/180 per degree (to first order).
    assert parts["yaw"].sp == pytest.approx(np.hypot(*p) * np.pi / 180.0, rel=1e-3)
    # Gimbal elevation and roll are nearly the same rotation at az = 90 (thesis 4.2): equal local partials.
    J = jacobian()
    col = {n: np.hypot(*J[:, i]) for i, n in enumerate(SOURCE_NAMES)}
    assert col["gimbal_el"] == pytest.approx(col["roll"], rel=1e-6)
    # SP is the slope of the secant; the slope method agrees for these near-linear curves.
    for p in parts.values():
        assert p.slope == pytest.approx(p.sp, rel=0.02)
        assert min(p.slope_plus, p.slope_minus) <= p.slope <= max(p.slope_plus, p.slope_minus)


def test_gamma_in_the_acceptance_range_and_close_to_the_thesis(parts):
    ps = tuple(parts.values())
    g_slope, g_sp = gamma(ps, "slope"), gamma(ps, "sp")
    assert 14.0 <= g_slope <= 16.5 and 14.0 <= g_sp <= 16.5
    assert g_slope == pytest.approx(15.5, rel=0.05) and g_sp == pytest.approx(14.6, rel=0.05)
    # eq. 4.3 by hand
    assert g_sp == pytest.approx(np.sqrt(sum((p.sp * p.uncertainty) ** 2 for p in ps)), rel=1e-12)


def test_gamma_with_better_roll_and_altitude_is_the_thesis_12_2_m():
    # Thesis 4.3: roll known to 3 deg and altitude to 5 m -> Gamma drops from 15.5 m to 12.2 m.
    u = Uncertainty(roll_deg=3.0, altitude_m=5.0)
    assert gamma(partials(uncertainty=u), "slope") == pytest.approx(12.2, abs=0.3)


def test_gaussian_radius_quantile_closed_forms():
    # Isotropic: R = s sqrt(-2 ln(1 - p)) (Rayleigh); degenerate: the 1-D two-sided quantile.
    assert gaussian_radius_quantile(4.0 * np.eye(2), 0.95) == pytest.approx(2.0 * np.sqrt(-2 * np.log(0.05)), rel=1e-9)
    assert gaussian_radius_quantile(np.diag([9.0, 0.0]), 0.95) == pytest.approx(3.0 * 1.959964, rel=1e-6)
    rng = np.random.default_rng(3)
    cov = np.array([[30.0, 12.0], [12.0, 9.0]])
    e = rng.multivariate_normal([0, 0], cov, size=400_000)
    assert gaussian_radius_quantile(cov, 0.95) == pytest.approx(np.quantile(np.hypot(*e.T), 0.95), rel=0.01)


def test_monte_carlo_r95_agrees_with_the_linearised_covariance(mc):
    assert mc.valid == mc.samples == 100_000
    lin = linearised_r95()
    assert mc.r95_m == pytest.approx(lin, rel=0.03)
    # Gamma = 2 sqrt(trace(cov)) for a linear F with sigma = U/2. The 95% radius of a 2-D normal is
    # 2.448 s = 0.866 Gamma when isotropic and 1.96 sigma = 0.98 Gamma when one-dimensional.
    g = gamma(partials(), "sp")
    assert 0.86 * g < mc.r95_m < 0.98 * g


def test_monte_carlo_shares_add_up_and_match_the_partials(mc, parts):
    assert sum(mc.shares.values()) == pytest.approx(1.0, abs=1e-12)
    # Independent sources, near-linear F: one-at-a-time mean squares add to the joint mean square.
    assert sum(mc.alone_ms_m2.values()) == pytest.approx(mc.rms_m**2, rel=0.03)
    # Share from the partials: (dF/di sigma_i)^2 over the sum, sigma = U/2.
    w = {n: (p.sp * p.uncertainty) ** 2 for n, p in parts.items()}
    tot = sum(w.values())
    for n in SOURCE_NAMES:
        assert mc.shares[n] == pytest.approx(w[n] / tot, abs=0.01)
    assert max(mc.shares, key=mc.shares.get) == "roll"  # thesis 4.2: roll dominates


def test_monte_carlo_is_deterministic_in_the_seed():
    a = monte_carlo(samples=2_000, seed=7)
    b = monte_carlo(samples=2_000, seed=7)
    c = monte_carlo(samples=2_000, seed=8)
    assert a.r95_m == b.r95_m and a.r95_m != c.r95_m


def test_bad_inputs_raise_value_errors():
    with pytest.raises(ValueError, match="horizon"):
        nominal_target(Nominal(gimbal_el_deg=-30.0))
    with pytest.raises(ValueError, match="ground"):
        nominal_target(Nominal(altitude_m=-1.0))
    with pytest.raises(ValueError, match="positive"):
        Uncertainty(roll_deg=0.0)
    with pytest.raises(ValueError, match="finite"):
        Nominal(roll_deg=float("nan"))
    with pytest.raises(ValueError, match="roll_deg"):
        partials(Nominal(gimbal_el_deg=-19.0))  # valid at the nominal, a sky ray at roll - 5 deg


def test_cli_json_shape(capsys):
    assert cli_main(["sensitivity", "--json", "--samples", "5000", "--seed", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["partials"]) == set(SOURCE_NAMES)
    for name, row in out["partials"].items():
        assert {"slope", "sp", "unit"} <= set(row)
        assert isinstance(row["slope"], float) and isinstance(row["sp"], float)
    assert out["partials"]["roll"]["unit"] == "m/deg"
    assert out["partials"]["altitude"]["unit"] == "m/m"
    assert out["partials"]["pixel_y"]["unit"] == "m/pixel"
    assert 14.0 <= out["gamma_m"]["slope"] <= 16.5 and 14.0 <= out["gamma_m"]["sp"] <= 16.5
    assert out["monte_carlo"]["samples"] == 5000
    assert out["monte_carlo"]["r95_m"] == pytest.approx(monte_carlo(samples=5000, seed=2).r95_m, rel=1e-12)


def test_cli_set_and_uncertainty_overrides(capsys):
    assert cli_main(["sensitivity", "--json", "--samples", "1000", "--set", "altitude_m=120",
                     "--uncertainty", "yaw_deg=1", "--set", "focal_px=1000"]) == 0  # aligned by hand # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert out["nominal"]["altitude_m"] == 120 and out["nominal"]["focal_px"] == 1000
    assert out["partials"]["yaw"]["uncertainty"] == 1
    # Doubling the altitude doubles the ground range; doubling f halves metres per pixel: x_ip unchanged.
    base = {p.name: p for p in partials()}
    assert out["partials"]["pixel_x"]["sp"] == pytest.approx(base["pixel_x"].sp, rel=1e-3)
    assert out["partials"]["gimbal_az"]["sp"] == pytest.approx(2 * base["gimbal_az"].sp, rel=1e-3)


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["--set", "rol_deg=3"], "roll_deg"),
        (["--uncertainty", "gimbal_az=1"], "gimbal_az_deg"),
        (["--uncertainty", "focal_px=1"], "pixel_y"),
        (["--set", "altitude_m"], "NAME=VALUE"),
        (["--set", "altitude_m=high"], "not a number"),
        (["--set", "gimbal_el_deg=-30"], "horizon"),
    ],
)
def test_cli_bad_input_exits_2_with_a_useful_message(capsys, argv, fragment):
    assert cli_main(["sensitivity", "--samples", "100", *argv]) == 2
    assert fragment in capsys.readouterr().err


def test_cli_table_prints(capsys):
    assert cli_main(["sensitivity", "--samples", "1000"]) == 0
    out = capsys.readouterr().out
    assert "Gamma" in out and "r95" in out and "gimbal_az" in out
