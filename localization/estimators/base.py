"""The estimator contract: one :class:`Observation` per frame in, an NED position out.

An estimator is any class with

- ``__init__(**params)``: ``params`` come from the scenario's ``estimators:``
  entry (``{name: LABEL, kind: KIND, params: {...}}``);
- ``update(obs: Observation) -> None``: called once for every frame that
  reaches the ground station, detected or not, used or not (caller-driven, as
  in filterpy: a frame without a detection is ``obs.pixel_xy is None``, the
  estimator's ``update(None)``);
- ``estimate(t_s) -> (3,) NED position in m, or None``: the target position
  at time ``t_s`` (moving-target estimators predict to it);
- optionally ``covariance(t_s) -> (2, 2) or (3, 3) m^2, or None``;
- ``reset()``: back to the state after construction.

:class:`Estimator` is the ``typing.Protocol`` of that contract,
``localization/estimators/template.py`` a template to copy, and
``docs/estimators.md`` the user's guide with a worked example.

The thesis's four filters (:mod:`localization.estimators.filters`) become
estimators through one adapter, :class:`PointFilterEstimator`, which feeds them
the ground points of *used* observations.
"""

from __future__ import annotations

import importlib
import inspect
import math
import re
from dataclasses import dataclass
from typing import Any, Callable, Optional, Protocol, runtime_checkable

import numpy as np

from localization.consider import FrameErrors, SampleWindow, wind_of
from localization.geometry import CameraIntrinsics, MountGeometry


@runtime_checkable
class TelemetryLike(Protocol):
    """What an estimator may read of the telemetry record paired with a frame."""

    t_s: float
    pos_ned_m: np.ndarray  # (3,) reported UAV position, m NED
    att_rad: np.ndarray  # (3,) reported roll, pitch, heading, rad
    gimbal_rad: np.ndarray  # (2,) commanded azimuth, elevation, rad
    course_rad: float  # GPS ground course, rad


@dataclass(frozen=True)
class Observation:
    """Everything the ground station knows about one frame (never the truth).

    ``t_s`` is the capture time (s). Without a detection ``pixel_xy``,
    ``ray_origin_ned_m``, ``ray_dir_ned`` and ``ground_ned_m`` are None.
    ``ground_ned_m`` is the flat-ground (or terrain) geolocation, None when
    the ray never met the ground. ``used`` says whether the frame passed the
    crosswind, slew and ray checks (the thesis filters take only used frames;
    other estimators may decide for themselves). ``registered_ne_m`` (2,) and
    ``registered_cov_m2`` (2, 2): the target's ground position by registering the frame to the
    operator's map (``localization.registration``), None when the frame was not registered.

    ``errors`` (:class:`localization.consider.FrameErrors`, or None): the error model the
    scenario declares, and whether the station corrected this frame's heading with a wind
    estimate; the built-in estimators' consider covariances read it, a plug-in may ignore it.
    """

    t_s: float
    pixel_xy: Optional[np.ndarray]  # (2,) px
    telemetry: TelemetryLike
    intrinsics: CameraIntrinsics
    mount: MountGeometry
    ray_origin_ned_m: Optional[np.ndarray]  # (3,) camera centre, m NED
    ray_dir_ned: Optional[np.ndarray]  # (3,) unit line of sight
    ground_ned_m: Optional[np.ndarray]  # (3,) geolocated point, m NED
    used: bool
    arrival_t_s: Optional[float] = None  # when the frame reached the ground station (s)
    registered_ne_m: Optional[np.ndarray] = None  # (2,) the target by map registration, m (north, east)
    registered_cov_m2: Optional[np.ndarray] = None  # (2, 2) its covariance, m^2
    errors: Optional[FrameErrors] = None  # the declared error model (consider covariances), or None

    @property
    def detected(self) -> bool:
        return self.pixel_xy is not None


@runtime_checkable
class Estimator(Protocol):
    """The plug-in interface; see the module docstring."""

    def update(self, obs: Observation) -> None: ...

    def estimate(self, t_s: float) -> Optional[np.ndarray]: ...

    def reset(self) -> None: ...


def has_covariance(est: Any) -> bool:
    return callable(getattr(est, "covariance", None))


class PointFilterEstimator:
    """Adapter: a 2-D point filter (``update(z | None, t_s)``, ``estimate``, ``covariance`` properties)
    as an :class:`Estimator`. It feeds the (north, east) of the ground point of each *used*
    observation and ``None`` otherwise; the estimate's down is that of the newest used ground point
    (the ground model's height there, 0 on the flat-ground datum).

    Covariance: when the observations carry a declared error model (``obs.errors``) and the filter
    is linear in its samples (it has a ``gain``, the K of its last update, or a ``window``), the
    consider covariance of :mod:`localization.consider` (the declared errors propagated through the
    filter's weights, per-run constants and the crab included); otherwise the filter's own
    (:meth:`own_covariance`)."""

    def __init__(self, point_filter):
        self.filter = point_filter
        self._journal: Optional[list] = None  # the consider terms' changes, for a ConsiderReplica (journal_consider)
        self.reset_consider()
        self._down_m = 0.0

    def reset_consider(self) -> None:
        self._consider: Any = None  # RecursiveConsider, or a SampleWindow (windowed filters)
        self._consider_off = False  # a used sample without consider terms: the filter's own covariance
        self._last_fe: Any = None
        self._model: Any = None
        if self._journal is not None:
            self._journal.append(("reset",))

    def journal_consider(self) -> None:
        """From now on, note every change to the consider terms, for :meth:`covariance_mirror`: a
        :class:`ConsiderReplica` elsewhere (the output worker's) repeats them and computes the same
        covariances, so that a recording's per-frame ellipses cost this process nothing but the
        notes. This estimator's own terms are then summed only when its covariance is asked for."""
        self._journal = []

    def update(self, obs: Observation) -> None:
        z = obs.ground_ned_m if obs.used else None
        if z is not None:
            self._down_m = float(z[2])
        # The thesis's ground station time-stamps a sample when it processes it (the arrival time).
        t = obs.t_s if obs.arrival_t_s is None else obs.arrival_t_s
        self.filter.update(None if z is None else z[:2], t_s=t)  # update(None): a missed measurement
        if z is not None and obs.errors is not None and not self._consider_off:
            self._consider_update(obs)

    def _consider_update(self, obs: Observation) -> None:
        from localization.consider import RecursiveConsider

        fe = obs.errors
        assert fe is not None
        if not fe.model.declares_anything:
            return
        window = getattr(self.filter, "n", None) if getattr(self.filter, "windowed", False) else None
        gain = getattr(self.filter, "gain", None)
        if window is None and gain is None:  # the filter did not take z (gated), or is not linear
            if not hasattr(self.filter, "gain"):
                self._consider_off = True
            return
        if obs.pixel_xy is None or obs.ray_dir_ned is None:  # no ray: no terms (localization.consider.point_sample)
            self._consider_off = True
            return
        # The terms themselves are computed when a covariance is asked for (deferred, vectorised).
        if fe.heading_corrected:
            self._last_fe = fe
        journal = self._journal
        if window is not None:
            if self._consider is None:
                self._consider = SampleWindow(fe.model.gps_white_ne_m)
                if journal is not None:
                    journal.append(("window", fe.model.gps_white_ne_m))
            self._consider.append(obs)
            self._consider.keep_last(int(window))  # the filter's window
            self._model = fe.model
            if journal is not None:
                journal.append(("append", obs, int(window)))
            return
        if self._consider is None:
            prior = getattr(self.filter, "prior_covariance", None)
            self._consider = RecursiveConsider(fe.model, 2, prior)
            if journal is not None:
                journal.append(("recursive", fe.model, None if prior is None else np.array(prior, float)))
        K = np.array(gain, float)
        self._consider.defer(K, obs)
        if journal is not None:
            journal.append(("defer", K, obs))

    def estimate(self, t_s: float) -> Optional[np.ndarray]:
        e = self.filter.estimate
        return None if e is None else np.array([e[0], e[1], self._down_m])

    def own_covariance(self, t_s: float) -> Optional[np.ndarray]:
        """The filter's own covariance (the sample scatter, or its model's P), without the consider terms."""
        return self.filter.covariance

    def _consider_gives_covariance(self) -> bool:
        c = self._consider
        if self._consider_off or c is None or self.filter.estimate is None:
            return False
        return bool(len(c)) if isinstance(c, SampleWindow) else bool(c.n)

    def covariance(self, t_s: float) -> Optional[np.ndarray]:
        if not self._consider_gives_covariance():
            return self.filter.covariance
        c = self._consider
        if isinstance(c, SampleWindow):
            return c.terms().covariance(self._model, wind_of(self._model, self._last_fe))
        return c.covariance()

    def covariance_mirror(self, t_s: float) -> tuple[list, bool, Optional[np.ndarray]]:
        """For a :class:`ConsiderReplica` (after :meth:`journal_consider`): ``(changes, consider, P)``, the
        changes to the consider terms since the last call (:meth:`ConsiderReplica.apply`), whether
        :meth:`covariance` is now the consider terms' (the replica's :meth:`ConsiderReplica.covariance`,
        not computed here), and else the covariance itself (the filter's own, or None)."""
        changes, self._journal = (self._journal or []), []
        if self._consider_gives_covariance():
            return changes, True, None
        return changes, False, self.filter.covariance

    def consider_parts(self) -> Optional[dict]:
        """The consider covariance split by source (diagnostics), or None."""
        c = self._consider
        if self._consider_off or c is None or isinstance(c, SampleWindow) or not c.n:
            return None
        return c.terms().parts(c.model, wind_of(c.model, c._last))

    def reset(self) -> None:
        self.filter.reset()
        self.reset_consider()
        self._down_m = 0.0


class ConsiderReplica:
    """The consider half of a :class:`PointFilterEstimator` kept elsewhere (the output worker's copy): it
    repeats the estimator's changes (:meth:`PointFilterEstimator.covariance_mirror`) on its own
    consider terms, in the same order with the same values, and so computes the same covariances
    bit for bit, with the same deferred sums."""

    def __init__(self) -> None:
        self._reset()

    def _reset(self) -> None:
        self.consider: Any = None
        self.last_fe: Any = None
        self.model: Any = None

    def apply(self, changes: list) -> None:
        from localization.consider import RecursiveConsider

        for change in changes:
            kind = change[0]
            if kind == "reset":
                self._reset()
            elif kind == "window":
                self.consider = SampleWindow(change[1])
            elif kind == "recursive":
                self.consider = RecursiveConsider(change[1], 2, change[2])
            elif kind == "append":
                _, obs, window = change
                if obs.errors.heading_corrected:
                    self.last_fe = obs.errors
                self.consider.append(obs)
                self.consider.keep_last(window)
                self.model = obs.errors.model
            elif kind == "defer":
                self.consider.defer(change[1], change[2])
            else:
                raise ValueError(f"unknown consider change {kind!r}")

    def covariance(self) -> np.ndarray:
        """:meth:`PointFilterEstimator.covariance` where it is the consider terms'."""
        c = self.consider
        if isinstance(c, SampleWindow):
            return c.terms().covariance(self.model, wind_of(self.model, self.last_fe))
        return c.covariance()


# --- parameter checks (shared by the built-ins; a plug-in may use them too) -------------------------


def param_bool(name: str, value: Any) -> bool:
    """``value`` if it is a real boolean, else ValueError naming ``name`` (YAML 1.2 reads ``no`` as text,
    and any non-empty text is truthy in Python, so ``crab: "no"`` must not mean true)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValueError(f"{name} must be true or false, got {value!r}")


def param_int(
    name: str, value: Any, lo: Optional[int] = None, hi: Optional[int] = None, *, none_ok: bool = False, what: str = ""
) -> Optional[int]:
    """``value`` as an int if it is a whole number (not a bool, not text) in [lo, hi], else ValueError
    naming ``name``, the range and ``what`` it counts; None passes when ``none_ok``."""
    if value is None and none_ok:
        return None
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not ok and isinstance(value, (float, np.floating)) and math.isfinite(value) and value == int(value):
        ok = True  # 10.0 is a whole number
    if ok and (lo is None or value >= lo) and (hi is None or value <= hi):
        return int(value)
    rng = (f"from {lo} to {hi}" if hi is not None else f">= {lo}") if lo is not None else (f"<= {hi}" if hi is not None else "")
    desc = " ".join(x for x in ("a whole number", rng, what) if x)
    raise ValueError(f"{name} must be {desc}{' or null' if none_ok else ''}, got {value!r}")


def param_number(
    name: str, value: Any, *, gt: Optional[float] = None, ge: Optional[float] = None, none_ok: bool = False, what: str = ""
) -> Optional[float]:
    """``value`` as a finite float (not a bool, not text) with ``value > gt`` / ``>= ge``, else ValueError
    naming ``name``; None passes when ``none_ok``."""
    if value is None and none_ok:
        return None
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if ok and math.isfinite(value) and (gt is None or value > gt) and (ge is None or value >= ge):
        return float(value)
    bound = f" > {gt}" if gt is not None else (f" >= {ge}" if ge is not None else "")
    desc = f"a finite number{bound}" + (f" ({what})" if what else "")
    raise ValueError(f"{name} must be {desc}{' or null' if none_ok else ''}, got {value!r}")


def param_problems(kind: str, factory: Callable, params: dict) -> list[tuple[Optional[str], str]]:
    """Every problem of ``params`` the constructor reports, as (param name or None, message).

    The constructor is tried with all ``params``; a ValueError/TypeError that names one of them (as
    the built-ins' messages do, first word) records it, drops that key (back to its default) and tries
    again, so that several bad values are all found. A message naming none of the given keys is
    recorded once against the whole entry (None). Construction runs the kind's own checks, so plug-ins
    get them too; it must not fly anything (estimators only build state in ``__init__``).
    """
    try:
        check_params(kind, factory, params)
    except ValueError as exc:
        return [(None, str(exc))]
    problems: list[tuple[Optional[str], str]] = []
    left = dict(params)
    for _ in range(len(params) + 1):
        try:
            est = factory(**left)
        except (ValueError, TypeError) as exc:
            msg = str(exc)
            words = re.findall(r"[A-Za-z_][A-Za-z0-9_]*", msg)
            key = next((w for w in words if w in left), None)
            if key is None:
                if not problems:  # a dropped key's default may clash with another key: not the user's
                    problems.append((None, msg))
                break
            problems.append((key, msg))
            left.pop(key)
            continue
        except Exception as exc:  # noqa: BLE001 (a plug-in constructor's own bug: the user's input, named)
            problems.append((None, f"its constructor raised{_where(exc)}: {type(exc).__name__}: {exc}"))
            break
        if not problems:
            missing = [m for m in ("update", "estimate", "reset") if not callable(getattr(est, m, None))]
            if missing:
                problems.append((None, f"estimator kind {kind!r} lacks {', '.join(missing)} (see docs/estimators.md)"))
        break
    return problems


# --- registry ------------------------------------------------------------------------------

# kind -> constructor taking the entry's params. Built-ins register here; a kind of the form
# ``package.module:Class`` is imported from the user's PYTHONPATH instead.
BUILTIN: dict[str, Callable[..., Estimator]] = {}


def register(kind: str):
    """Class decorator / function: make ``kind`` a built-in estimator name."""

    def deco(factory):
        BUILTIN[kind] = factory
        return factory

    return deco


def _thesis_filter(name: str):
    def make(**params):
        from localization.estimators.filters import make_filter

        return PointFilterEstimator(make_filter(name, **params))

    make.__name__ = f"thesis_{name}"
    make.__doc__ = f"The thesis's {name} filter behind the estimator adapter."
    setattr(make, "filter_name", name)  # read back by _signature (getattr): a function's attribute, untyped
    return make


for _name in ("true_average", "moving_average", "rls", "kalman"):
    BUILTIN[_name] = _thesis_filter(_name)


def _load_builtins() -> None:
    """Import the modules whose estimators register themselves (later methods)."""
    for mod in ("triangulation", "bias_ls", "cv_kalman", "imm", "map_registration"):
        try:
            importlib.import_module(f"localization.estimators.{mod}")
        except ModuleNotFoundError as exc:
            if exc.name != f"localization.estimators.{mod}":
                raise


def builtin_kinds() -> list[str]:
    _load_builtins()
    return sorted(BUILTIN)


def _where(exc: BaseException) -> str:
    """`` (at FILE:LINE)`` of where ``exc`` was raised (a SyntaxError: the line it names), or ""."""
    if isinstance(exc, SyntaxError) and exc.filename:
        return f" (at {exc.filename}:{exc.lineno})"
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return f" (at {tb.tb_frame.f_code.co_filename}:{tb.tb_lineno})" if tb is not None else ""


def resolve_kind(kind: str) -> Callable[..., Estimator]:
    """The constructor for ``kind``: a built-in name or ``package.module:Class``.

    Raises ValueError naming the built-ins, or saying what failed to import.
    """
    if ":" in kind:
        mod_name, _, attr = kind.partition(":")
        try:
            mod = importlib.import_module(mod_name)
        except ImportError as exc:
            raise ValueError(f"estimator kind {kind!r}: cannot import module {mod_name!r} ({exc}); is its folder on PYTHONPATH?") from None
        except Exception as exc:  # noqa: BLE001 (a plug-in's own bug at import: the user's input, named)
            raise ValueError(
                f"estimator kind {kind!r}: importing module {mod_name!r} failed{_where(exc)}: {type(exc).__name__}: {exc}"
            ) from None
        try:
            return getattr(mod, attr)
        except AttributeError:
            raise ValueError(f"estimator kind {kind!r}: module {mod_name!r} has no {attr!r}") from None
    if kind not in BUILTIN:  # the later methods' modules (scipy.optimize) only when asked for
        _load_builtins()
    try:
        return BUILTIN[kind]
    except KeyError:
        raise ValueError(
            f"unknown estimator kind {kind!r}; built-in kinds: {', '.join(sorted(BUILTIN))}, or 'package.module:Class' for your own"
        ) from None


def _signature(factory: Callable) -> "inspect.Signature | None":
    """The constructor signature behind ``factory`` (a thesis filter's own for its adapter), or None."""
    target = factory
    name = getattr(factory, "filter_name", None)
    if name is not None:
        from localization.estimators.filters import FILTERS

        target = FILTERS[name]
    try:
        return inspect.signature(target)
    except (TypeError, ValueError):
        return None


def signature_names(factory: Callable) -> "set[str] | None":
    """The keyword names ``factory`` takes, or None when it takes any (``**kwargs``) or has no
    signature to read."""
    sig = _signature(factory)
    if sig is None or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values()):
        return None
    return {p for p, v in sig.parameters.items() if p != "self" and v.kind is not inspect.Parameter.VAR_POSITIONAL}


def check_params(kind: str, factory: Callable, params: dict) -> None:
    """ValueError if ``params`` do not fit the constructor's signature (before anything flies)."""
    sig = _signature(factory)
    if sig is None:
        return
    try:
        sig.bind(**params)
    except TypeError:
        valid = ", ".join(p for p in sig.parameters if p != "self") or "(none)"
        raise ValueError(f"estimator kind {kind!r} got params {sorted(params)}; it takes: {valid}") from None


def make_estimator(kind: str, params: dict | None = None) -> Estimator:
    """Build one estimator and check that it has the contract's methods."""
    params = dict(params or {})
    factory = resolve_kind(kind)
    check_params(kind, factory, params)
    try:
        est = factory(**params)
    except (ValueError, TypeError):
        raise  # the documented way to refuse parameters: the message names them
    except Exception as exc:  # noqa: BLE001 (a plug-in constructor's own bug: the user's input, named)
        raise ValueError(f"estimator kind {kind!r}: its constructor raised{_where(exc)}: {type(exc).__name__}: {exc}") from None
    missing = [m for m in ("update", "estimate", "reset") if not callable(getattr(est, m, None))]
    if missing:
        raise ValueError(f"estimator kind {kind!r} lacks {', '.join(missing)} (see docs/estimators.md)")
    return est


def observation_from(
    t_s: float,
    pixel_xy,
    telemetry: TelemetryLike,
    intrinsics: CameraIntrinsics,
    mount: MountGeometry,
    *,
    used: bool = True,
    ground_down_m: float = 0.0,
    arrival_t_s: Optional[float] = None,
    errors: Optional[FrameErrors] = None,
) -> Observation:
    """The :class:`Observation` of one frame from its pixel (or None) and telemetry, with the
    flat-ground geolocation at ``ground_down_m`` (tests build them so)."""
    from localization.geometry import geolocate

    if pixel_xy is None:
        return observation_from_geolocation(t_s, None, telemetry, intrinsics, mount, None, False, arrival_t_s, errors)
    px = np.asarray(pixel_xy, float).reshape(2)
    geo = geolocate(px, telemetry.pos_ned_m, telemetry.att_rad, telemetry.gimbal_rad, intrinsics, mount, ground_down_m=ground_down_m)
    return observation_from_geolocation(t_s, px, telemetry, intrinsics, mount, geo, used, arrival_t_s, errors)


def observation_from_geolocation(
    t_s, pixel_xy, telemetry, intrinsics, mount, geo, used: bool, arrival_t_s: Optional[float] = None, errors: Optional[FrameErrors] = None
) -> Observation:
    """The :class:`Observation` of one frame whose pixel was already geolocated (``geo``, one row)."""
    arrival = t_s if arrival_t_s is None else arrival_t_s
    if pixel_xy is None or geo is None:
        return Observation(t_s, None, telemetry, intrinsics, mount, None, None, None, False, arrival, errors=errors)
    origin = geo.camera_ned_m[0].copy()
    ray = geo.unscaled_ned_m[0] - origin
    norm = math.sqrt(ray.dot(ray))  # np.linalg.norm of a real vector: sqrt(x.dot(x)), without its dispatch
    ray_dir = ray / norm if np.isfinite(norm) and norm > 0 else None
    ok = bool(geo.valid[0])
    ground = geo.target_ned_m[0].copy() if ok else None
    return Observation(t_s, pixel_xy, telemetry, intrinsics, mount, origin, ray_dir, ground, bool(used and ok), arrival, errors=errors)
