"""Typed JSBSim wrapper for the Zagi flying wing (``aircraft/zagi``).

SI units and a local NED frame whose origin is the home point (geodetic
latitude/longitude/height on WGS84, the ellipsoid JSBSim uses). JSBSim
property names appear only in this module.

JSBSim flies the aircraft over a home point at height 0 with its standard
atmosphere shifted so that sea level has the ISA temperature and pressure of
the real home height: the air density at the aircraft is that of the real
height, and JSBSim's turbulence model, which looks at the altitude above sea
level, sees the height above home (MIL-F-8785C's low-altitude model is
defined on height above ground; unshifted, a 1400 m home would put a 60 m
orbit in its medium-altitude branch). Positions are reported in the home NED
frame; ``ZagiFDM.geodetic`` converts them to real latitude, longitude, height.

Sign conventions (also in ``aircraft/zagi/zagi.xml`` and docs/aircraft.md):
elevons deflect positive trailing-edge down; ``elevator_rad`` = mean of the two
elevons (+ gives a nose-down moment), ``aileron_rad`` = half their difference,
left minus right (+ rolls right wing down); throttle 0..1.
"""

from __future__ import annotations

import logging
import math
import os
import struct
import threading
from dataclasses import dataclass

import numpy as np

from localization.geometry import wrap_pi  # noqa: F401 (guidance and autopilot import it from here too)
from sim.config.errors import UavlocInputError
from sim.config.paths import AIRCRAFT_DIR, REPO_ROOT  # noqa: F401 (re-exported: other modules import it from here)
from sim.vehicle.wind import TurbulenceType, WindConfig

MODEL_NAME = "zagi"

FT_M = 0.3048
LBF_N = 4.4482216152605
MASS_KG = 1.56
# 1.0 of JSBSim's normalised elevator/aileron command = 25 deg of delta_e / delta_a (zagi.xml)
SURFACE_NORM_RAD = math.radians(25.0)
ELEVON_LIMIT_RAD = math.radians(25.0)
DEFAULT_FDM_RATE_HZ = 100

# WGS84, as in JSBSim's default planet and pymap3d's default ellipsoid
_WGS84_A_M = 6378137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)

_TURB_TYPE_CODE = {TurbulenceType.NONE: 0, TurbulenceType.MILSPEC: 3, TurbulenceType.TUSTIN: 4}

# Properties read every step, in this order (see _build_state).
_STATE_PROPS = (
    "position/lat-geod-rad",
    "position/long-gc-rad",
    "position/geod-alt-ft",
    "velocities/v-north-fps",
    "velocities/v-east-fps",
    "velocities/v-down-fps",
    "attitude/phi-rad",
    "attitude/theta-rad",
    "attitude/psi-rad",
    "velocities/p-rad_sec",
    "velocities/q-rad_sec",
    "velocities/r-rad_sec",
    "forces/fbx-total-lbs",
    "forces/fby-total-lbs",
    "forces/fbz-total-lbs",
    "velocities/vt-fps",
    "aero/alpha-rad",
    "aero/beta-rad",
    "atmosphere/total-wind-north-fps",
    "atmosphere/total-wind-east-fps",
    "atmosphere/total-wind-down-fps",
)


@dataclass(frozen=True, slots=True)
class ControlInputs:
    """Surface and throttle commands: elevator_rad (+ nose down), aileron_rad (+ right roll), throttle 0..1."""

    elevator_rad: float = 0.0
    aileron_rad: float = 0.0
    throttle: float = 0.0


@dataclass(frozen=True, slots=True)
class AircraftState:
    """Aircraft state at time t_s. Arrays are read-only.

    pos_ned_m (3,) CG position in the home NED frame; vel_ned_mps (3,) velocity over ground;
    euler_rad (3,) roll, pitch, yaw (3-2-1, yaw in (-pi, pi]); omega_body_rps (3,) p, q, r;
    accel_body_mps2 (3,) specific force at the CG in body axes (what an accelerometer reads:
    non-gravitational force / mass; about (0, 0, -9.8) in level flight); airspeed_mps true
    airspeed; alpha_rad, beta_rad aerodynamic angles; course_rad course over ground in
    (-pi, pi]; wind_ned_mps (3,) total wind (steady + gust + turbulence) at the aircraft;
    altitude_m = -pos_ned_m[2] (above home). Geodetic coordinates: ``ZagiFDM.geodetic``.
    """

    t_s: float
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    euler_rad: np.ndarray
    omega_body_rps: np.ndarray
    accel_body_mps2: np.ndarray
    airspeed_mps: float
    alpha_rad: float
    beta_rad: float
    course_rad: float
    wind_ned_mps: np.ndarray
    altitude_m: float

    @property
    def roll_rad(self) -> float:
        return float(self.euler_rad[0])

    @property
    def pitch_rad(self) -> float:
        return float(self.euler_rad[1])

    @property
    def yaw_rad(self) -> float:
        return float(self.euler_rad[2])

    @property
    def groundspeed_mps(self) -> float:
        """Horizontal speed over ground."""
        return math.hypot(float(self.vel_ned_mps[0]), float(self.vel_ned_mps[1]))

    @property
    def north_east_m(self) -> tuple[float, float]:
        """(north, east) of ``pos_ned_m`` as floats (guidance and orbit bookkeeping need no array)."""
        return float(self.pos_ned_m[0]), float(self.pos_ned_m[1])

    @property
    def body_rates_rps(self) -> tuple[float, float, float]:
        """(p, q, r) as floats (``omega_body_rps`` without the array)."""
        w = self.omega_body_rps
        return float(w[0]), float(w[1]), float(w[2])

    @property
    def pos_ned_floats(self) -> tuple[float, float, float]:
        """``pos_ned_m`` as three floats (the envelope checks need no array)."""
        p = self.pos_ned_m
        return float(p[0]), float(p[1]), float(p[2])


@dataclass(frozen=True, slots=True)
class TrimResult:
    """Wings-level trim found by JSBSim at start (constant altitude unless flight_path_deg was set)."""

    airspeed_mps: float
    alpha_rad: float
    pitch_rad: float
    controls: ControlInputs


_K_ACCEL = LBF_N / MASS_KG  # lbf -> specific force m/s^2
_set = object.__setattr__
# read-only float64 arrays straight from packed doubles (cheaper than np.array + flags.writeable = False)
_frombuffer = np.frombuffer
_pack3 = struct.Struct("3d").pack
_pack15 = struct.Struct("15d").pack


def _fill_position(s: _FDMState) -> None:
    """Position as floats and the scalar fields (what guidance and the autopilot read)."""
    r = s._raw
    pn, pe, pd = s._frame.ned_from_geodetic_rad(r[0], r[1], r[2] * FT_M)
    _set(s, "_ned", (pn, pe, pd))
    _set(s, "north_east_m", (pn, pe))
    _set(s, "altitude_m", -pd)
    _fill_scalars(s)


def _fill_ned(s: _FDMState) -> None:
    """The position floats alone. A state read on demand reads only the three properties of the
    position (the orbit bookkeeping looks at every autopilot tick's position and at nothing else of
    most of them); the same doubles and arithmetic as :func:`_fill_position`."""
    fdm = s._fdm
    if fdm is None or fdm._steps != s._step:  # an eager state, or one read after its step (its snapshot, or raises)
        lat, lon, h_ft = s._raw[:3]
    else:
        get, nodes = fdm._get_double, fdm._state_nodes
        lat, lon, h_ft = get(nodes[0]), get(nodes[1]), get(nodes[2])
    pn, pe, pd = s._frame.ned_from_geodetic_rad(lat, lon, h_ft * FT_M)
    _set(s, "_ned", (pn, pe, pd))
    _set(s, "north_east_m", (pn, pe))
    _set(s, "altitude_m", -pd)


def _fill_scalars(s: _FDMState) -> None:
    """The scalar fields other than the position's."""
    r = s._raw
    _set(s, "course_rad", math.atan2(r[4] * FT_M, r[3] * FT_M))
    _set(s, "airspeed_mps", r[15] * FT_M)
    _set(s, "alpha_rad", r[16])
    _set(s, "beta_rad", r[17])


def _fill_pos_array(s: _FDMState) -> None:
    """``pos_ned_m``, the read-only array of the position floats."""
    _set(s, "pos_ned_m", _frombuffer(_pack3(*s._ned)))


def _fill_vectors(s: _FDMState) -> None:
    """The other arrays (telemetry, camera), views of one read-only buffer as before."""
    r = s._raw
    k = _K_ACCEL
    buf = _frombuffer(_pack15(
        r[3] * FT_M, r[4] * FT_M, r[5] * FT_M, r[6], r[7], wrap_pi(r[8]), r[9], r[10], r[11],
        r[12] * k, r[13] * k, r[14] * k, r[18] * FT_M, r[19] * FT_M, r[20] * FT_M,
    ))  # aligned by hand # fmt: skip
    _set(s, "vel_ned_mps", buf[0:3])
    _set(s, "euler_rad", buf[3:6])
    _set(s, "omega_body_rps", buf[6:9])
    _set(s, "accel_body_mps2", buf[9:12])
    _set(s, "wind_ned_mps", buf[12:15])


def _fill_raw(s: _FDMState) -> None:
    """The JSBSim properties of a state made by :meth:`ZagiFDM.run_step`, read when first needed, which
    must be before the FDM's next step (they are that step's values only until then)."""
    fdm = s._fdm
    if fdm is None or fdm._steps != s._step:
        raise RuntimeError(
            f"the FDM state of step {s._step} was first read after step {fdm and fdm._steps}: "
            f"read a state before the next step, or use ZagiFDM.step"
        )
    _set(s, "_raw", tuple(map(fdm._get_double, fdm._state_nodes)))


_FILL = {
    "_raw": _fill_raw,
    **dict.fromkeys(("_ned", "north_east_m", "altitude_m"), _fill_ned),
    **dict.fromkeys(("course_rad", "airspeed_mps", "alpha_rad", "beta_rad"), _fill_scalars),
    "pos_ned_m": _fill_pos_array,
    **dict.fromkeys(("vel_ned_mps", "euler_rad", "omega_body_rps", "accel_body_mps2", "wind_ned_mps"), _fill_vectors),
}


class _FDMState(AircraftState):
    """An :class:`AircraftState` of one FDM step, filled in on demand.

    ``ZagiFDM.step`` reads the raw JSBSim properties (one snapshot per step, so the
    values are those of that step whenever they are looked at) but builds a field,
    e.g. the numpy array ``pos_ned_m``, only when it is first read: most steps
    between the autopilot, telemetry and camera ticks are never looked at. Each
    field is computed from the same properties with the same arithmetic as an
    eagerly built state, so the values are bit-identical; once built, a field is an
    ordinary slot (read at full speed). ``step`` fills the position group at once (every
    step's position is read, by guidance or the orbit bookkeeping), with ``north_east_m`` as
    floats; ``pos_ned_m`` is built from them when read. The scalar accessors (``roll_rad``,
    ``pitch_rad``, ``yaw_rad``, ``groundspeed_mps``, ``body_rates_rps``) answer
    from the raw values without building arrays.
    """

    # north_east_m: a slot here, a property in the base; _fdm, _step: the FDM and its step count of a state
    # whose properties are read on demand (ZagiFDM.run_step), else None
    __slots__ = ("_raw", "_frame", "_ned", "north_east_m", "_fdm", "_step")

    def __reduce__(self):  # copies and pickles are plain AircraftStates with the same values
        return AircraftState, tuple(getattr(self, f) for f in AircraftState.__dataclass_fields__)

    def __getattr__(self, name: str):  # called only for a field slot not filled yet
        fill = _FILL.get(name)
        if fill is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        fill(self)
        return getattr(self, name)

    @property
    def roll_rad(self) -> float:
        return self._raw[6]

    @property
    def pitch_rad(self) -> float:
        return self._raw[7]

    @property
    def yaw_rad(self) -> float:
        return (self._raw[8] + math.pi) % (2.0 * math.pi) - math.pi  # wrap_pi, inlined

    @property
    def body_rates_rps(self) -> tuple[float, float, float]:
        r = self._raw
        return r[9], r[10], r[11]

    @property
    def groundspeed_mps(self) -> float:
        r = self._raw
        return math.hypot(r[3] * FT_M, r[4] * FT_M)

    @property
    def pos_ned_floats(self) -> tuple[float, float, float]:
        return self._ned  # (the floats pos_ned_m is built from)


_new_state = object.__new__


def _fdm_state(t_s: float, raw: tuple, frame: LocalFrame) -> _FDMState:
    s = _new_state(_FDMState)
    _set(s, "t_s", t_s)
    _set(s, "_raw", raw)
    _set(s, "_frame", frame)
    _set(s, "_fdm", None)
    return s


def _fdm_state_on_demand(t_s: float, fdm: ZagiFDM) -> _FDMState:
    s = _new_state(_FDMState)
    _set(s, "t_s", t_s)
    _set(s, "_frame", fdm._jsb_frame)
    _set(s, "_fdm", fdm)
    _set(s, "_step", fdm._steps)
    return s


def isa_temperature_pressure(height_m: float) -> tuple[float, float]:
    """ISA troposphere temperature (K) and pressure (Pa) at a geometric height (m)."""
    h_geopotential = 6356766.0 * height_m / (6356766.0 + height_m)
    temperature = 288.15 - 0.0065 * h_geopotential
    return temperature, 101325.0 * (temperature / 288.15) ** 5.255877


class LocalFrame:
    """Geodetic <-> local NED about a home point (WGS84). Scalar fast path for the per-step state."""

    def __init__(self, lat_deg: float, lon_deg: float, height_m: float) -> None:
        self.lat_deg, self.lon_deg, self.height_m = float(lat_deg), float(lon_deg), float(height_m)
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        self._origin = self._ecef(lat, lon, height_m)
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        self._R = ((-sl * co, -sl * so, cl), (-so, co, 0.0), (-cl * co, -cl * so, -sl))
        self._flat = (*self._origin, *self._R[0], *self._R[1][:2], *self._R[2])  # for the per-step fast path

    @staticmethod
    def _ecef(lat_rad: float, lon_rad: float, h_m: float) -> tuple[float, float, float]:
        s, c = math.sin(lat_rad), math.cos(lat_rad)
        n = _WGS84_A_M / math.sqrt(1.0 - _WGS84_E2 * s * s)
        return ((n + h_m) * c * math.cos(lon_rad), (n + h_m) * c * math.sin(lon_rad), (n * (1.0 - _WGS84_E2) + h_m) * s)

    def ned_from_geodetic_rad(self, lat_rad: float, lon_rad: float, h_m: float) -> tuple[float, float, float]:
        """Local NED (m) of a geodetic point (rad, rad, m); same result as pymap3d.geodetic2ned."""
        # _ecef and the rotation written out in one function (called every FDM step): same operations
        o0, o1, o2, r00, r01, r02, r10, r11, r20, r21, r22 = self._flat
        s, c = math.sin(lat_rad), math.cos(lat_rad)
        n = _WGS84_A_M / math.sqrt(1.0 - _WGS84_E2 * s * s)
        dx = (n + h_m) * c * math.cos(lon_rad) - o0
        dy = (n + h_m) * c * math.sin(lon_rad) - o1
        dz = (n * (1.0 - _WGS84_E2) + h_m) * s - o2
        return r00 * dx + r01 * dy + r02 * dz, r10 * dx + r11 * dy, r20 * dx + r21 * dy + r22 * dz

    def geodetic_from_ned(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, height_m) of a local NED point, via pymap3d."""
        import pymap3d  # ~70 ms to import; needed once per FDM construction, not to import this module

        lat, lon, h = pymap3d.ned2geodetic(north_m, east_m, down_m, self.lat_deg, self.lon_deg, self.height_m)
        return float(lat), float(lon), float(h)


_LOG = logging.getLogger("sim.vehicle.fdm.jsbsim")
_LOGGER_CLASS = None
_LOGGERS: dict[int, object] = {}


def _python_logger(jsbsim):
    """A JSBSim FGLogger that forwards records to Python logging (library code does not print).

    JSBSim's info and warnings go to DEBUG/INFO, its errors to ERROR, except while trimming: a
    failed trim ("udot doesn't appear to be trimmable") is raised as UavlocInputError instead."""
    global _LOGGER_CLASS
    if _LOGGER_CLASS is None:

        class _ToLogging(jsbsim.FGLogger):
            def __init__(self) -> None:
                super().__init__()
                self._level, self._parts = 2, []
                self.demote = False  # True while a failure is reported by raising instead

            def set_level(self, level) -> None:
                self._level, self._parts = int(level), []

            def file_location(self, filename: str, line: int) -> None:
                self._parts.append(f"{filename}:{line}: ")

            def message(self, message: str) -> None:
                self._parts.append(message)

            def format(self, format) -> None:
                pass

            def flush(self) -> None:
                text = "".join(self._parts).strip()
                self._parts = []
                if text:
                    level = logging.DEBUG if self._level <= 2 else logging.INFO if self._level == 3 else logging.ERROR
                    if self.demote:
                        level = logging.DEBUG
                    _LOG.log(level, "%s", text)

        _LOGGER_CLASS = _ToLogging
    return _LOGGER_CLASS()


def _jsbsim():
    # The banner is printed by FGFDMExec's constructor unless the debug level is 0 first.
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    import jsbsim

    jsbsim.FGJSBBase().debug_lvl = 0
    if hasattr(jsbsim, "set_logger"):  # JSBSim >= 1.3: thread-local logger, set for this thread
        tid = threading.get_ident()
        if tid not in _LOGGERS:  # keep a reference: JSBSim does not own the Python object
            _LOGGERS[tid] = _python_logger(jsbsim)
        jsbsim.set_logger(_LOGGERS[tid])
    return jsbsim


class ZagiFDM:
    """The Zagi in JSBSim, trimmed wings-level at the requested airspeed and altitude at construction.

    home_lat_deg, home_lon_deg, home_alt_m: NED origin (geodetic, WGS84; JSBSim's flat ground
    is at the home height and its atmosphere is ISA at the true height). pos_ne_m: initial
    (north, east) m. altitude_m: initial height above home. heading_deg: initial heading,
    clockwise from north (in a crosswind the course differs). airspeed_mps: trim airspeed.
    flight_path_deg: trimmed climb angle through the air (0 = level; steeper than full throttle
    can hold raises UavlocInputError). fdm_rate_hz: JSBSim integration rate. seed: scenario
    seed (JSBSim's random seeds are derived from it). wind: steady wind, turbulence and gusts
    (the aircraft is trimmed in the steady wind: it starts at airspeed_mps through the air).
    """

    def __init__(
        self,
        home_lat_deg: float,
        home_lon_deg: float,
        home_alt_m: float = 0.0,
        *,
        pos_ne_m: tuple[float, float] = (0.0, 0.0),
        altitude_m: float = 60.0,
        heading_deg: float = 0.0,
        airspeed_mps: float = 13.0,
        flight_path_deg: float = 0.0,
        fdm_rate_hz: int = DEFAULT_FDM_RATE_HZ,
        seed: int = 0,
        wind: WindConfig | None = None,
    ) -> None:
        from sim.config import (
            limits as L,  # the schema's limits (aircraft.fdm_rate_hz, initial.*)
        )

        if int(fdm_rate_hz) != fdm_rate_hz or not L.FDM_RATE_HZ_MIN <= fdm_rate_hz <= L.FDM_RATE_HZ_MAX:
            raise UavlocInputError(f"fdm_rate_hz must be an integer in {L.FDM_RATE_HZ_MIN}..{L.FDM_RATE_HZ_MAX} Hz, got {fdm_rate_hz}")
        if not L.TRIM_AIRSPEED_MPS_MIN <= airspeed_mps <= L.TRIM_AIRSPEED_MPS_MAX:
            raise UavlocInputError(
                f"airspeed_mps {airspeed_mps} is outside the Zagi's trimmable range "
                f"{L.TRIM_AIRSPEED_MPS_MIN:g}..{L.TRIM_AIRSPEED_MPS_MAX:g} m/s"
            )
        if altitude_m <= L.MIN_INITIAL_ALTITUDE_M:
            raise UavlocInputError(f"altitude_m must be > {L.MIN_INITIAL_ALTITUDE_M:g} m (the aircraft starts airborne), got {altitude_m}")
        jsbsim = _jsbsim()
        self.rate_hz = int(fdm_rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        self.frame = LocalFrame(home_lat_deg, home_lon_deg, home_alt_m)  # the real home
        self._jsb_frame = LocalFrame(home_lat_deg, home_lon_deg, 0.0)  # JSBSim's home, at height 0
        self.home_alt_m = float(home_alt_m)
        self._wind = wind or WindConfig()

        fdm = jsbsim.FGFDMExec(str(REPO_ROOT), None)
        fdm.set_aircraft_path("aircraft")
        # dt before loading: FCS filters and rate limits take their discrete coefficients at load time
        fdm.set_dt(self.dt_s)
        if not fdm.load_model(MODEL_NAME):
            raise RuntimeError(f"JSBSim could not load {AIRCRAFT_DIR / MODEL_NAME / (MODEL_NAME + '.xml')}")
        self._fdm = fdm
        rng = np.random.default_rng(seed)
        sim_seed, atm_seed = (int(s) for s in rng.integers(1, 2**31 - 1, size=2))
        fdm["simulation/randomseed"] = sim_seed
        fdm["atmosphere/randomseed"] = atm_seed  # FGWinds keeps its own generator once seeded

        temperature_k, pressure_pa = isa_temperature_pressure(home_alt_m)
        atmosphere = fdm.get_atmosphere()
        atmosphere.set_temperature(temperature_k, 0.0, jsbsim.eTemperature.eKelvin)
        atmosphere.set_pressure_SL(jsbsim.ePressure.ePascals, pressure_pa)

        lat, lon, h = self._jsb_frame.geodetic_from_ned(float(pos_ne_m[0]), float(pos_ne_m[1]), -float(altitude_m))
        fdm["ic/lat-geod-deg"] = lat
        fdm["ic/long-gc-deg"] = lon
        fdm["ic/terrain-elevation-ft"] = 0.0
        fdm["ic/h-sl-ft"] = h / FT_M
        fdm["ic/psi-true-deg"] = heading_deg
        fdm["ic/phi-deg"] = 0.0
        fdm["ic/vt-fps"] = airspeed_mps / FT_M
        fdm["ic/gamma-deg"] = flight_path_deg  # after the airspeed: setting vt resets the flight path
        fdm.run_ic()
        trim = jsbsim.FGTrim(fdm, jsbsim.TrimMode.LONGITUDINAL)
        logger = _LOGGERS.get(threading.get_ident())
        if logger is not None:
            logger.demote = True
        try:
            ok = trim.do_trim()
        except jsbsim.TrimFailureError:
            ok = False
        finally:
            if logger is not None:
                logger.demote = False
        if not ok:
            raise UavlocInputError(
                f"the Zagi does not trim at {airspeed_mps} m/s with flight path {flight_path_deg} deg at {altitude_m} m; "
                f"use {L.TRIM_AIRSPEED_MPS_MIN:g}..{L.TRIM_AIRSPEED_MPS_MAX:g} m/s and a flight path the throttle can hold"
            )
        # Move the trim routine's pitch trim into the elevator command the autopilot owns.
        elevator_norm = fdm["fcs/elevator-cmd-norm"] + fdm["fcs/pitch-trim-cmd-norm"]
        aileron_norm = fdm["fcs/aileron-cmd-norm"] + fdm["fcs/roll-trim-cmd-norm"]
        fdm["fcs/pitch-trim-cmd-norm"] = 0.0
        fdm["fcs/roll-trim-cmd-norm"] = 0.0
        fdm["fcs/elevator-cmd-norm"] = elevator_norm
        fdm["fcs/aileron-cmd-norm"] = aileron_norm
        if np.any(self._wind.steady.ned_mps != 0.0):
            self._restart_in_wind(self._wind.steady.ned_mps)
        self.trim = TrimResult(
            airspeed_mps=fdm["velocities/vt-fps"] * FT_M,
            alpha_rad=fdm["aero/alpha-rad"],
            pitch_rad=fdm["attitude/theta-rad"],
            controls=ControlInputs(
                elevator_rad=elevator_norm * SURFACE_NORM_RAD,
                aileron_rad=aileron_norm * SURFACE_NORM_RAD,
                throttle=fdm["fcs/throttle-cmd-norm"],
            ),
        )
        self.controls = self.trim.controls

        pm = fdm.get_property_manager()
        self._state_nodes = tuple(pm.get_node(p, False) for p in _STATE_PROPS)
        self._getters = tuple(node.get_double_value for node in self._state_nodes)
        self._get_double = type(self._state_nodes[0]).get_double_value  # map()ped over the nodes
        self._run_jsbsim = fdm.run
        self._applied: ControlInputs | None = None  # the controls the JSBSim inputs hold now
        self._in_elevator = pm.get_node("fcs/elevator-cmd-norm", False)
        self._in_aileron = pm.get_node("fcs/aileron-cmd-norm", False)
        self._in_throttle = pm.get_node("fcs/throttle-cmd-norm", False)
        self._gust_nodes = tuple(pm.get_node(f"atmosphere/gust-{c}-fps", False) for c in ("north", "east", "down"))
        self.set_wind(self._wind)
        self._steps = 0
        self.state = self._build_state()

    def _restart_in_wind(self, wind_ned_mps: np.ndarray) -> None:
        # The trim is done in still air: JSBSim's IC wind handling does not keep the airspeed
        # vector in a crosswind, and run_ic() / the trim reset atmosphere/wind-* to the IC wind.
        # Restart from the trimmed attitude with ground velocity = air velocity + wind, then set
        # the wind, so the aircraft starts trimmed relative to the moving air.
        fdm = self._fdm
        att = [fdm[f"attitude/{a}-rad"] for a in ("phi", "theta", "psi")]
        vel = [fdm[f"velocities/v-{c}-fps"] for c in ("north", "east", "down")]
        w = wind_ned_mps / FT_M
        fdm["ic/vw-mag-fps"] = 0.0
        fdm["ic/phi-rad"], fdm["ic/theta-rad"], fdm["ic/psi-true-rad"] = att
        fdm["ic/vn-fps"], fdm["ic/ve-fps"], fdm["ic/vd-fps"] = (v + wc for v, wc in zip(vel, w))
        fdm.run_ic()
        fdm["atmosphere/wind-north-fps"], fdm["atmosphere/wind-east-fps"], fdm["atmosphere/wind-down-fps"] = (float(x) for x in w)
        fdm.suspend_integration()  # recompute airspeed, alpha, forces with the wind, without advancing
        fdm.run()
        fdm.resume_integration()

    # -- wind -----------------------------------------------------------------------------
    @property
    def wind(self) -> WindConfig:
        return self._wind

    def set_wind(self, wind: WindConfig) -> None:
        """Apply a wind configuration now (steady wind, turbulence model; gusts follow sim time)."""
        fdm = self._fdm
        self._wind = wind
        w = wind.steady.ned_mps / FT_M
        fdm["atmosphere/wind-north-fps"] = float(w[0])
        fdm["atmosphere/wind-east-fps"] = float(w[1])
        fdm["atmosphere/wind-down-fps"] = float(w[2])
        turb = wind.turbulence
        fdm["atmosphere/turb-type"] = _TURB_TYPE_CODE[turb.type]
        fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = turb.windspeed_20ft_mps / FT_M
        fdm["atmosphere/turbulence/milspec/severity"] = int(turb.severity) if turb.enabled else 0
        for node in self._gust_nodes:
            node.set_double_value(0.0)
        self._gusty = bool(wind.gusts)

    # -- stepping -------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Simulated time since the start (s), counted in whole steps."""
        return self._steps * self.dt_s

    @property
    def steps(self) -> int:
        return self._steps

    def _apply(self, controls: ControlInputs) -> None:
        self.controls = controls
        self._in_elevator.set_double_value(controls.elevator_rad / SURFACE_NORM_RAD)
        self._in_aileron.set_double_value(controls.aileron_rad / SURFACE_NORM_RAD)
        self._in_throttle.set_double_value(min(1.0, max(0.0, controls.throttle)))
        self._applied = controls

    def _run_one(self) -> None:
        if self._gusty:
            for node, v in zip(self._gust_nodes, self._wind.gust_ned_mps(self.t_s)):
                node.set_double_value(v / FT_M)
        if not self._run_jsbsim():
            raise RuntimeError("JSBSim stopped")
        self._steps += 1

    def step(self, controls: ControlInputs) -> AircraftState:
        """Advance one FDM step (dt_s) with these controls; returns (and stores) the new state.

        The state's fields are built when first read (values as of this step, see
        :class:`_FDMState`). Passing the same ControlInputs object as the previous step
        skips re-writing the JSBSim inputs (they still hold exactly those values)."""
        if controls is not self._applied:
            self._apply(controls)
        if self._gusty:
            self._run_one()
        else:
            if not self._run_jsbsim():
                raise RuntimeError("JSBSim stopped")
            self._steps += 1
        self.state = s = _fdm_state(self._steps * self.dt_s, tuple(map(self._get_double, self._state_nodes)), self._jsb_frame)
        _fill_position(s)  # every step's position is read (guidance or orbit bookkeeping): fill it now
        return s

    def run_step(self) -> AircraftState:
        """Advance one FDM step with the JSBSim inputs as they are (an autopilot inside JSBSim sets them);
        returns (and stores) the new state, whose properties are read when it is first looked at: the
        steps nobody looks at cost JSBSim's run() alone. Read it before the next step (a later first read
        raises RuntimeError); the values are those :meth:`step` would have given."""
        self._run_one()
        self.state = s = _fdm_state_on_demand(self._steps * self.dt_s, self)
        return s

    def step_n(self, n_steps: int, controls: ControlInputs) -> AircraftState:
        """``n_steps`` FDM steps holding the controls; the same as n_steps :meth:`step` calls."""
        return self.advance(controls, n_steps)

    def advance(self, controls: ControlInputs, n_steps: int) -> AircraftState:
        """Advance n_steps FDM steps holding the controls (cheaper than n step() calls)."""
        if controls is not self._applied:
            self._apply(controls)
        for _ in range(int(n_steps)):
            self._run_one()
        self.state = self._build_state()
        return self.state

    # -- state ----------------------------------------------------------------------------
    def _build_state(self) -> AircraftState:
        """The state now (lazily filled; see :class:`_FDMState`)."""
        return _fdm_state(self._steps * self.dt_s, tuple(map(self._get_double, self._state_nodes)), self._jsb_frame)

    def _build_state_eager(self) -> AircraftState:
        """The former eager build, kept as the reference the lazy state must equal bit for bit."""
        (lat, lon, h_ft, vn, ve, vd, phi, theta, psi, p, q, r, fx, fy, fz, vt, alpha, beta, wn, we, wd) = [get() for get in self._getters]
        h = h_ft * FT_M
        pn, pe, pd = self._jsb_frame.ned_from_geodetic_rad(lat, lon, h)
        vn, ve, vd = vn * FT_M, ve * FT_M, vd * FT_M
        k = LBF_N / MASS_KG
        buf = np.array((pn, pe, pd, vn, ve, vd, phi, theta, wrap_pi(psi), p, q, r, fx * k, fy * k, fz * k, wn * FT_M, we * FT_M, wd * FT_M))
        buf.flags.writeable = False
        return AircraftState(
            t_s=self._steps * self.dt_s,
            pos_ned_m=buf[0:3],
            vel_ned_mps=buf[3:6],
            euler_rad=buf[6:9],
            omega_body_rps=buf[9:12],
            accel_body_mps2=buf[12:15],
            airspeed_mps=vt * FT_M,
            alpha_rad=alpha,
            beta_rad=beta,
            course_rad=math.atan2(ve, vn),
            wind_ned_mps=buf[15:18],
            altitude_m=-pd,
        )

    def geodetic(self, pos_ned_m) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, height_m) on WGS84 of a position in the home NED frame (pymap3d)."""
        return self.frame.geodetic_from_ned(float(pos_ned_m[0]), float(pos_ned_m[1]), float(pos_ned_m[2]))

    # -- extra read-outs (not per-step) ---------------------------------------------------
    @property
    def elevons_rad(self) -> tuple[float, float]:
        """Actual (left, right) elevon deflections after servo lag, rate and travel limits."""
        return self._fdm["fcs/zagi/left-elevon-pos-rad"], self._fdm["fcs/zagi/right-elevon-pos-rad"]

    @property
    def thrust_n(self) -> float:
        return self._fdm["propulsion/zagi/thrust-lbs"] * LBF_N

    @property
    def air_density_kgpm3(self) -> float:
        return self._fdm["atmosphere/rho-slugs_ft3"] * 515.378818

    def aero_forces_body_n(self) -> np.ndarray:
        """(3,) aerodynamic force in body axes, N (for model checks)."""
        f = self._fdm
        return np.array([f["forces/fbx-aero-lbs"], f["forces/fby-aero-lbs"], f["forces/fbz-aero-lbs"]]) * LBF_N

    def aero_moments_body_nm(self) -> np.ndarray:
        """(3,) aerodynamic moment about the CG in body axes, N m (for model checks)."""
        f = self._fdm
        return np.array([f["moments/l-aero-lbsft"], f["moments/m-aero-lbsft"], f["moments/n-aero-lbsft"]]) * LBF_N * FT_M
