"""Wind: configuration, steady wind and gusts in the FDM, turbulence intensity against
MIL-F-8785C, and seeding (same seed -> identical runs, different seeds -> different air)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config.scenario import WindSpec

from sim.config.errors import UavlocInputError
from sim.vehicle.autopilot import Autopilot
from sim.vehicle.fdm import ZagiFDM
from sim.vehicle.flight import fly
from sim.vehicle.guidance import Orbit, StraightLine
from sim.world import wind_config_of
from sim.vehicle.wind import (
    KNOT_MPS,
    Gust,
    SteadyWind,
    Turbulence,
    TurbulenceType,
    WindConfig,
)

HOME = (40.2338, -111.6585, 0.0)
FT = 0.3048


def test_steady_wind_direction_is_where_it_blows_from():
    np.testing.assert_allclose(SteadyWind(2.0, 270.0).ned_mps, [0.0, 2.0, 0.0], atol=1e-12)  # westerly: air moves east
    np.testing.assert_allclose(SteadyWind(2.0, 0.0).ned_mps, [-2.0, 0.0, 0.0], atol=1e-12)  # northerly: moves south
    np.testing.assert_allclose(SteadyWind(2.0, 135.0, down_mps=-0.5).ned_mps, [math.sqrt(2), -math.sqrt(2), -0.5])
    with pytest.raises(UavlocInputError):
        SteadyWind(-1.0, 0.0)


def test_turbulence_presets_and_validation():
    mod = Turbulence.preset("moderate")
    assert mod.type is TurbulenceType.MILSPEC and mod.severity == 4
    assert mod.windspeed_20ft_mps == pytest.approx(30 * KNOT_MPS)
    assert Turbulence.preset("light", "tustin").type is TurbulenceType.TUSTIN
    assert not Turbulence.preset("none").enabled
    with pytest.raises(UavlocInputError, match="severity 0"):
        Turbulence("milspec", 0, 5.0)
    with pytest.raises(UavlocInputError, match="type"):
        Turbulence("dryden", 4, 5.0)
    with pytest.raises(UavlocInputError):
        Turbulence.preset("gale")


def test_gust_profile_and_config_from_the_scenario_section():
    g = Gust(10.0, 4.0, (0.0, 3.0, -1.0))
    assert g.factor(9.99) == 0.0 and g.factor(14.01) == 0.0
    assert g.factor(12.0) == pytest.approx(1.0)
    assert g.factor(11.0) == pytest.approx(0.5)
    cfg = wind_config_of(
        WindSpec.model_validate(
            {
                "steady": {"speed_mps": 2.24, "from_deg": 270},
                "turbulence": {"type": "milspec", "severity": "moderate"},
                "gusts": [{"start_s": 10, "duration_s": 4, "amplitude_ned_mps": [0, 3, -1]}],
            }
        )
    )
    assert cfg.gust_ned_mps(12.0) == pytest.approx((0.0, 3.0, -1.0))
    assert cfg.turbulence.severity == 4 and cfg.steady.speed_mps == 2.24
    assert cfg.turbulence.windspeed_20ft_mps == pytest.approx(30 * 0.514444)  # the moderate preset's W20
    assert cfg.gusts == (Gust(10.0, 4.0, (0.0, 3.0, -1.0)),) and cfg.steady == SteadyWind(2.24, 270.0)
    w20 = wind_config_of(WindSpec(turbulence={"type": "tustin", "severity": "severe", "windspeed_20ft_mps": 5.0}))
    assert w20.turbulence == Turbulence(TurbulenceType.TUSTIN, 6, 5.0)  # the preset's severity, the given W20


def test_the_default_wind_is_the_sections():
    assert wind_config_of(WindSpec()) == WindConfig()
    assert not WindConfig().turbulence.enabled and not np.any(WindConfig().steady.ned_mps)


def test_steady_wind_moves_the_aircraft_with_the_air():
    """Ground velocity = air velocity + wind; a pure headwind takes its speed off the ground speed."""
    wind = WindConfig(steady=SteadyWind(3.0, 0.0))  # from the north
    fdm = ZagiFDM(*HOME, altitude_m=60.0, heading_deg=0.0, wind=wind)
    ap = Autopilot(fdm.trim, fdm_rate_hz=fdm.rate_hz)
    h = fly(fdm, ap, StraightLine((0.0, 0.0), 0.0, 60.0, 13.0), 30.0)
    np.testing.assert_allclose(h.wind_ned_mps, np.tile([-3.0, 0.0, 0.0], (len(h.t_s), 1)), atol=1e-9)
    assert h.airspeed_mps[0] == pytest.approx(13.0, abs=1e-6)  # trimmed in the moving air
    late = h.after(10.0)
    gs = np.hypot(h.vel_ned_mps[late, 0], h.vel_ned_mps[late, 1])
    assert np.mean(gs) == pytest.approx(np.mean(h.airspeed_mps[late]) - 3.0, abs=0.02)


def test_set_wind_in_flight_and_discrete_gust():
    fdm = ZagiFDM(*HOME, altitude_m=60.0, wind=WindConfig(gusts=(Gust(2.0, 2.0, (0.0, 4.0, 0.0)),)))
    c = fdm.trim.controls
    assert fdm.advance(c, 150).wind_ned_mps == pytest.approx([0.0, 0.0, 0.0])  # t = 1.5: before the gust
    np.testing.assert_allclose(fdm.advance(c, 150).wind_ned_mps, [0.0, 4.0, 0.0], atol=1e-3)  # t = 3.0: peak
    np.testing.assert_allclose(fdm.advance(c, 150).wind_ned_mps, [0.0, 0.0, 0.0], atol=1e-9)  # t = 4.5: over
    fdm.set_wind(WindConfig(steady=SteadyWind(2.0, 90.0)))
    np.testing.assert_allclose(fdm.step(c).wind_ned_mps, [0.0, -2.0, 0.0], atol=1e-9)  # easterly
    assert fdm.wind.steady.from_deg == 90.0


def _turbulent_orbit(seed: int, seconds: float, turbulence: Turbulence):
    fdm = ZagiFDM(*HOME, pos_ne_m=(0.0, -50.0), altitude_m=60.0, seed=seed, wind=WindConfig(turbulence=turbulence))
    ap = Autopilot(fdm.trim, fdm_rate_hz=fdm.rate_hz)
    return fly(fdm, ap, Orbit((0.0, 0.0), 50.0, 1, 60.0), seconds)


@pytest.mark.slow
def test_turbulence_intensity_follows_mil_f_8785c_low_altitude_model():  # a 600 s flight
    turb = Turbulence.preset("moderate")
    h = _turbulent_orbit(seed=11, seconds=600.0, turbulence=turb)
    m = h.after(30.0)
    h_ft = np.mean(h.altitude_m[m]) / FT
    sigma_w = 0.1 * turb.windspeed_20ft_mps
    sigma_u = sigma_w / (0.177 + 0.000823 * h_ft) ** 0.4
    w = h.wind_ned_mps[m]
    # vertical scale length L_w = h (~ 60 m, 4.6 s at 13 m/s): many correlation times in 570 s
    assert np.std(w[:, 2]) == pytest.approx(sigma_w, rel=0.25)
    # horizontal scale length L_u ~ 220 m (17 s): fewer independent samples, looser bound
    assert np.std(w[:, 0]) == pytest.approx(sigma_u, rel=0.4)
    assert np.std(w[:, 1]) == pytest.approx(sigma_u, rel=0.4)
    assert abs(np.mean(w[:, 2])) < 0.3 * sigma_w


def test_same_seed_identical_different_seed_different():
    turb = Turbulence.preset("moderate")
    a = _turbulent_orbit(5, 30.0, turb)
    b = _turbulent_orbit(5, 30.0, turb)
    c = _turbulent_orbit(6, 30.0, turb)
    for name in ("pos_ned_m", "euler_rad", "omega_body_rps", "wind_ned_mps", "airspeed_mps", "controls"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert np.abs(a.wind_ned_mps - c.wind_ned_mps).max() > 0.5
    assert np.abs(a.pos_ned_m - c.pos_ned_m).max() > 0.1
    # without turbulence the seed does not matter
    calm = Turbulence()
    np.testing.assert_array_equal(_turbulent_orbit(1, 10.0, calm).pos_ned_m, _turbulent_orbit(2, 10.0, calm).pos_ned_m)


def test_tustin_turbulence_runs_too():
    h = _turbulent_orbit(3, 60.0, Turbulence.preset("light", "tustin"))
    assert np.all(np.isfinite(h.pos_ned_m))
    assert np.std(h.wind_ned_mps[:, 2]) > 0.2
