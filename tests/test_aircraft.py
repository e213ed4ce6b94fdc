"""The Zagi JSBSim model: loading, trim and climb performance, aerodynamics against an
independent implementation of the Beard & McLain build-up, elevon mixing and limits,
propeller data, local frame."""

from __future__ import annotations

import importlib.util
import math
import xml.etree.ElementTree as ET

import numpy as np
import pymap3d
import pytest
from scipy.optimize import fsolve

from sim.config.errors import UavlocInputError
from sim.vehicle.autopilot import Autopilot
from sim.vehicle.fdm import (
    AIRCRAFT_DIR,
    REPO_ROOT,
    ControlInputs,
    LocalFrame,
    ZagiFDM,
    isa_temperature_pressure,
)
from sim.vehicle.flight import best_climb_mps, throttle_for_climb
from sim.vehicle.guidance import Waypoints

HOME = (40.2338, -111.6585, 0.0)

# Beard & McLain Table E.1 (Zagi) with the changes documented in docs/aircraft.md
S, B, C = 0.2589, 1.4224, 0.3302
MASS = 1.56
CL0, CLA, CLQ, CLDE = 0.09167, 3.5016, 2.8932, 0.2724
CDP, E_OSW, CDDE = 0.0254, 0.9, 0.3045
CM0, CMA, CMQ, CMDE = 0.05, -0.5675, -1.3990, -0.3254  # Cm0 changed from -0.02338
CYB = -0.3006  # changed (winglets)
CLB, CLP, CLR, CLDA = -0.02854, -0.3209, 0.03066, 0.1682
CNB, CNP, CNR, CNDA = 0.0476, -0.01297, -0.0245, -0.00328  # Cnbeta, Cnr changed (winglets)
M_BLEND, ALPHA0 = 50.0, 0.4712


def book_coefficients(alpha, beta, v, p, q, r, d_left, d_right):
    """(CL, CD, CY, Cl, Cm, Cn) of the book's nonlinear build-up with the stall blend."""
    de, da = 0.5 * (d_left + d_right), 0.5 * (d_left - d_right)
    sig = (1 + math.exp(-M_BLEND * (alpha - ALPHA0)) + math.exp(M_BLEND * (alpha + ALPHA0))) / (
        (1 + math.exp(-M_BLEND * (alpha - ALPHA0))) * (1 + math.exp(M_BLEND * (alpha + ALPHA0)))
    )
    cl_lin = CL0 + CLA * alpha
    cl_alpha = (1 - sig) * cl_lin + sig * 2 * math.copysign(1, alpha) * math.sin(alpha) ** 2 * math.cos(alpha)
    ar = B * B / S
    cd_alpha = (1 - sig) * (CDP + cl_lin**2 / (math.pi * E_OSW * ar)) + sig * 2 * math.sin(alpha) ** 2
    ph, qh, rh = p * B / (2 * v), q * C / (2 * v), r * B / (2 * v)
    return (
        cl_alpha + CLQ * qh + CLDE * de,
        cd_alpha + CDDE * 0.5 * (abs(d_left) + abs(d_right)),
        CYB * beta,
        CLB * beta + CLP * ph + CLR * rh + CLDA * da,
        CM0 + CMA * alpha + CMQ * qh + CMDE * de,
        CNB * beta + CNP * ph + CNR * rh + CNDA * da,
    )


def book_body_forces_moments(alpha, beta, v, rho, p, q, r, d_left, d_right):
    cl, cd, cy, cl_roll, cm, cn = book_coefficients(alpha, beta, v, p, q, r, d_left, d_right)
    qs = 0.5 * rho * v * v * S
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    # wind axes -> body (JSBSim Tw2b); wind-axis force (-D, Y, -L)
    t_w2b = np.array([[ca * cb, -ca * sb, -sa], [sb, cb, 0.0], [sa * cb, -sa * sb, ca]])
    forces = t_w2b @ np.array([-cd * qs, cy * qs, -cl * qs])
    moments = np.array([qs * B * cl_roll, qs * C * cm, qs * B * cn])
    return forces, moments


def test_model_lives_in_repo_and_loads_silently(capfd):
    assert (AIRCRAFT_DIR / "zagi" / "zagi.xml").is_file()
    assert AIRCRAFT_DIR.parent == REPO_ROOT
    fdm = ZagiFDM(*HOME)
    fdm.step(fdm.trim.controls)
    out, err = capfd.readouterr()
    assert out == "" and err == ""  # no JSBSim banner or warnings on the console


def test_trim_at_13mps_is_reasonable_and_matches_an_independent_solution():
    fdm = ZagiFDM(*HOME, altitude_m=60.0, airspeed_mps=13.0)
    trim, s = fdm.trim, fdm.state
    assert 0.30 <= trim.controls.throttle <= 0.80
    assert math.radians(3) < trim.alpha_rad < math.radians(12)
    assert abs(trim.controls.elevator_rad) < math.radians(10)
    assert trim.controls.aileron_rad == pytest.approx(0.0, abs=1e-9)
    assert s.airspeed_mps == pytest.approx(13.0, abs=1e-6)
    assert trim.pitch_rad == pytest.approx(trim.alpha_rad, abs=1e-6)  # level: gamma = 0

    # Independent solution of the book equations: lift/moment balance gives alpha and delta_e,
    # the axial balance gives the thrust. Weight from the specific force (steady flight).
    rho, v = fdm.air_density_kgpm3, 13.0
    weight = MASS * float(np.linalg.norm(s.accel_body_mps2))
    qs = 0.5 * rho * v * v * S

    def residual(x):
        a, de = x
        cl, cd, *_, cm, _ = book_coefficients(a, 0.0, v, 0.0, 0.0, 0.0, de, de)
        z = qs * (-cd * math.sin(a) - cl * math.cos(a)) + weight * math.cos(a)
        return [z, cm]

    alpha, de = fsolve(residual, [0.1, -0.05], xtol=1e-12)
    cl, cd, *_ = book_coefficients(alpha, 0.0, v, 0.0, 0.0, 0.0, de, de)
    thrust = weight * math.sin(alpha) + qs * (cd * math.cos(alpha) - cl * math.sin(alpha))
    assert trim.alpha_rad == pytest.approx(alpha, abs=math.radians(0.01))
    assert trim.controls.elevator_rad == pytest.approx(de, abs=math.radians(0.01))
    assert fdm.thrust_n == pytest.approx(thrust, rel=2e-3)


def test_trim_holds_open_loop_for_a_while():
    fdm = ZagiFDM(*HOME, altitude_m=60.0)
    s = fdm.advance(fdm.trim.controls, 10 * fdm.rate_hz)
    assert abs(s.altitude_m - 60.0) < 0.3
    assert abs(s.airspeed_mps - 13.0) < 0.1
    assert abs(s.roll_rad) < math.radians(1.0)


def test_climbs_faster_than_1p5_mps_at_full_throttle():
    assert throttle_for_climb(1.5) < 1.0
    best = best_climb_mps()
    assert best >= 1.5
    assert throttle_for_climb(best - 0.05) < 1.0 < throttle_for_climb(best + 0.05)  # it is the full-throttle root

    # the trimmed 1.5 m/s climb really climbs at 1.5 m/s through the air
    fdm = ZagiFDM(*HOME, altitude_m=60.0, flight_path_deg=math.degrees(math.asin(1.5 / 13.0)))
    s = fdm.advance(fdm.trim.controls, 5 * fdm.rate_hz)
    assert (s.altitude_m - 60.0) / 5.0 == pytest.approx(1.5, abs=0.05)
    assert s.airspeed_mps == pytest.approx(13.0, abs=0.1)


def test_aerodynamics_match_the_book_build_up_in_manoeuvring_flight():
    fdm = ZagiFDM(*HOME, altitude_m=60.0)
    ap = Autopilot(fdm.trim, fdm_rate_hz=fdm.rate_hz)
    route = Waypoints([[0, 0], [150, 0], [150, 150], [-50, 100]], altitude_m=75.0, airspeed_mps=15.0, loop=True)
    state, checked, rates_seen = fdm.state, 0, []
    for k in range(60 * fdm.rate_hz):
        if k % ap.decimation == 0:
            controls = ap.compute(route.command(state), state)
        state = fdm.step(controls)
        if k % 150 == 75:
            p, q, r = state.omega_body_rps
            d_left, d_right = fdm.elevons_rad
            f_ref, m_ref = book_body_forces_moments(
                state.alpha_rad, state.beta_rad, state.airspeed_mps, fdm.air_density_kgpm3, p, q, r, d_left, d_right
            )
            qs = 0.5 * fdm.air_density_kgpm3 * state.airspeed_mps**2 * S
            # agreement to 2e-5 in every coefficient (typical values 1e-3 .. 0.6)
            np.testing.assert_allclose(fdm.aero_forces_body_n() / qs, f_ref / qs, rtol=0, atol=2e-5)
            ref_len = qs * np.array([B, C, B])
            np.testing.assert_allclose(fdm.aero_moments_body_nm() / ref_len, m_ref / ref_len, rtol=0, atol=2e-5)
            rates_seen.append(abs(p) + abs(q) + abs(r))
            checked += 1
    assert checked == 40
    assert max(rates_seen) > 0.3  # some samples are in turns, not just straight flight


def test_elevon_mixing_signs_rate_and_travel_limits():
    fdm = ZagiFDM(*HOME, altitude_m=100.0)
    t = fdm.trim.controls
    # mixing: left = e + a, right = e - a (positive trailing edge down)
    fdm.advance(ControlInputs(t.elevator_rad, math.radians(3), t.throttle), 30)
    left, right = fdm.elevons_rad
    assert left == pytest.approx(t.elevator_rad + math.radians(3), abs=1e-4)
    assert right == pytest.approx(t.elevator_rad - math.radians(3), abs=1e-4)
    # positive aileron rolls right, positive elevator pitches nose down
    assert fdm.state.omega_body_rps[0] > 0.1
    fdm = ZagiFDM(*HOME, altitude_m=100.0)
    s = fdm.advance(ControlInputs(t.elevator_rad + math.radians(3), 0.0, t.throttle), 20)
    assert s.omega_body_rps[1] < -0.05

    # a full-throw step is slew-limited at 300 deg/s and clipped at 25 deg per surface
    fdm = ZagiFDM(*HOME, altitude_m=100.0)
    lefts = []
    for _ in range(30):
        fdm.step(ControlInputs(math.radians(20), math.radians(20), t.throttle))
        lefts.append(fdm.elevons_rad[0])
    rates = np.diff(np.r_[t.elevator_rad, lefts]) * fdm.rate_hz
    assert rates.max() == pytest.approx(math.radians(300), rel=1e-3)
    assert max(lefts) == pytest.approx(math.radians(25), abs=1e-9)
    assert fdm.elevons_rad[1] == pytest.approx(0.0, abs=1e-3)  # 20 - 20 deg


def test_local_frame_matches_pymap3d():
    frame = LocalFrame(40.2338, -111.6585, 1387.0)
    rng = np.random.default_rng(3)
    for _ in range(20):
        lat = 40.2338 + rng.uniform(-0.02, 0.02)
        lon = -111.6585 + rng.uniform(-0.02, 0.02)
        h = 1387.0 + rng.uniform(-50, 300)
        expected = pymap3d.geodetic2ned(lat, lon, h, 40.2338, -111.6585, 1387.0)
        got = frame.ned_from_geodetic_rad(math.radians(lat), math.radians(lon), h)
        np.testing.assert_allclose(got, expected, atol=1e-6)
        back = frame.geodetic_from_ned(*got)
        assert back == pytest.approx((lat, lon, h), abs=1e-7)


def test_initial_state_is_where_it_was_asked_to_be():
    fdm = ZagiFDM(40.2338, -111.6585, 1387.0, pos_ne_m=(120.0, -35.0), altitude_m=80.0, heading_deg=135.0)
    s = fdm.state
    np.testing.assert_allclose(s.pos_ned_m, [120.0, -35.0, -80.0], atol=0.02)
    assert s.altitude_m == pytest.approx(80.0, abs=0.02)
    lat, lon, h = fdm.geodetic(s.pos_ned_m)
    assert h == pytest.approx(1467.0, abs=0.02)
    assert (lat, lon) == pytest.approx(pymap3d.ned2geodetic(120.0, -35.0, -80.0, 40.2338, -111.6585, 1387.0)[:2], abs=1e-7)
    # the air is the ISA air of the true height, 1467 m
    t_k, p_pa = isa_temperature_pressure(1467.0)
    assert fdm.air_density_kgpm3 == pytest.approx(p_pa / (287.05287 * t_k), rel=1e-4)
    assert math.degrees(s.yaw_rad) == pytest.approx(135.0, abs=1e-6)
    assert math.degrees(s.course_rad) == pytest.approx(135.0, abs=1e-6)
    assert s.t_s == 0.0
    # steady level flight: the accelerometer reads -g along the body z axis tilted by theta
    g = float(np.linalg.norm(s.accel_body_mps2))
    assert g == pytest.approx(9.80, abs=0.03)
    np.testing.assert_allclose(s.accel_body_mps2, [g * math.sin(s.pitch_rad), 0.0, -g * math.cos(s.pitch_rad)], atol=1e-3)
    with pytest.raises(ValueError):
        s.pos_ned_m[0] = 0.0  # read-only
    s2 = fdm.step(fdm.trim.controls)
    assert s2.t_s == pytest.approx(fdm.dt_s) and fdm.state is s2


@pytest.mark.parametrize(
    "kwargs, word",
    [({"fdm_rate_hz": 7}, "fdm_rate_hz"), ({"airspeed_mps": 40.0}, "airspeed"), ({"altitude_m": 0.0}, "airborne")],
)
def test_bad_inputs_are_input_errors(kwargs, word):
    with pytest.raises(UavlocInputError, match=word):
        ZagiFDM(*HOME, **kwargs)


def test_generated_propeller_is_a_plausible_10x6():
    spec = importlib.util.spec_from_file_location("make_propulsion", AIRCRAFT_DIR / "zagi" / "tools" / "make_propulsion.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    j = np.arange(0.0, 0.81, 0.05)
    ct, cp = mod.coefficients(j)
    eta = j * ct / cp
    # typical published thin-electric 10-inch data: static CT ~ 0.1, CP ~ 0.04-0.05,
    # zero thrust a little above J = pitch / diameter = 0.6, best efficiency ~ 0.7
    assert 0.08 < ct[0] < 0.12 and 0.03 < cp[0] < 0.06
    j_zero = np.interp(0.0, -ct, j)
    assert 0.6 < j_zero < 0.8
    assert 0.6 < eta[ct > 0].max() < 0.8
    # the checked-in thrust table is the generator's current output (spot checks)
    root = ET.parse(AIRCRAFT_DIR / "zagi" / "Systems" / "propulsion.xml").getroot()
    rows = [line.split() for line in root.find(".//tableData").text.strip().splitlines()]
    throttles = np.array(rows[0], float)
    table = {float(r[0]): np.array(r[1:], float) for r in rows[1:]}
    for v, thr in [(0.0, 1.0), (12.0, 0.6), (14.0, 0.75), (20.0, 0.9)]:
        assert table[v][np.argmin(abs(throttles - thr))] == pytest.approx(mod.operating_point(v, thr)[0], abs=2e-3)
