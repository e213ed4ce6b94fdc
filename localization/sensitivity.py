"""Chapter 4 of the thesis: how measurement uncertainty becomes localization error.

The target location F (eq. 4.2) is the flat-ground geolocation of the image
centre at the nominal conditions of Table 4.2. Each of the ten sources of
Table 4.1 is perturbed alone and the horizontal error (distance of the
perturbed estimate from the nominal one, m) is measured:

- slope method: the least-squares slope, through the origin, of the error
  against the size of the perturbation |delta| sampled evenly over
  -U..+U. The thesis reads "the slope of each curve" off its Figures
  4.1-4.3, which plot the error (a distance, so >= 0) over -U..+U; the error
  is linear in |delta| to first order, and its slope is the partial's
  magnitude. The one-sided slopes (0..+U and -U..0) are kept too: for roll
  they differ (1.67 vs 1.94 m/deg), which is the curvature the thesis's
  2.0 m/deg slope vs 1.7 m/deg SP for roll and elevation hints at.
- sequential perturbation (Moffat 1988, the thesis's ref. [27]): perturb by
  +U and -U, partial = mean of the two absolute changes / U.
- Gamma (eq. 4.3) = sqrt(sum_i (dF/di U_i)^2) for either set of partials.

Beyond the thesis, a Monte Carlo propagation draws all ten sources at once
as independent normals with sigma = U / 2 (the thesis reads its bounds as
95%) and reports the 95% horizontal error radius r95 and each source's share
of the error budget (one source at a time, its mean squared error over the
sum of them; with independent sources and a near-linear F the one-at-a-time
mean squares add up to the joint one). A linearised estimate (numeric
Jacobian, Gaussian radius quantile) cross-checks r95.

Units: angles in degrees (partials m/deg), positions in m (m/m), pixels
(m/pixel). Library functions return dataclasses and raise ValueError.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from statistics import NormalDist

import numpy as np

from localization.geometry import CameraIntrinsics, RayStatus, geolocate


@dataclass(frozen=True)
class Source:
    """One error source of Table 4.1: partial name, field name, partial unit."""

    name: str  # partial's name, e.g. "gimbal_az"
    field: str  # Nominal/Uncertainty field, e.g. "gimbal_az_deg"
    unit: str  # unit of the partial derivative
    symbol: str  # the thesis's symbol
    thesis_slope: float  # Table 4.3, slope column
    thesis_sp: float  # Table 4.3, sequential perturbation column


SOURCES: tuple[Source, ...] = (
    Source("gimbal_az", "gimbal_az_deg", "m/deg", "alpha_az", 1.2, 1.1),
    Source("gimbal_el", "gimbal_el_deg", "m/deg", "alpha_el", 2.0, 1.7),
    Source("roll", "roll_deg", "m/deg", "phi", 2.0, 1.7),
    Source("pitch", "pitch_deg", "m/deg", "theta", 1.1, 1.1),
    Source("yaw", "yaw_deg", "m/deg", "psi", 0.8, 0.8),
    Source("north", "north_m", "m/m", "x_uav", 1.0, 1.0),
    Source("east", "east_m", "m/m", "y_uav", 1.0, 1.0),
    Source("altitude", "altitude_m", "m/m", "h_uav", 0.8, 0.8),
    Source("pixel_x", "pixel_x", "m/pixel", "x_ip", 0.2, 0.15),
    Source("pixel_y", "pixel_y", "m/pixel", "y_ip", 0.16, 0.19),
)
SOURCE_NAMES: tuple[str, ...] = tuple(s.name for s in SOURCES)
THESIS_GAMMA_M = {"slope": 15.5, "sp": 14.6}  # eq. 4.3


@dataclass(frozen=True)
class Nominal:
    """Nominal conditions of Table 4.2 (plus the project's focal length, px)."""

    gimbal_az_deg: float = 90.0
    gimbal_el_deg: float = 30.0
    roll_deg: float = 20.0
    pitch_deg: float = 5.0
    yaw_deg: float = 0.0
    north_m: float = 0.0
    east_m: float = 0.0
    altitude_m: float = 60.0
    pixel_x: float = 320.0
    pixel_y: float = 240.0
    focal_px: float = 500.0

    def __post_init__(self) -> None:
        _check_finite(self)

    def vector(self) -> np.ndarray:
        """(10,) source values in SOURCES order (deg, m, px)."""
        return np.array([getattr(self, s.field) for s in SOURCES], dtype=float)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Default camera (640 x 480, centre 320, 240) with fx = fy = focal_px."""
        return CameraIntrinsics(fx_px=self.focal_px, fy_px=self.focal_px)


@dataclass(frozen=True)
class Uncertainty:
    """The +- bounds U of Table 4.1 (deg, m, px), read as 95% bounds."""

    gimbal_az_deg: float = 0.5
    gimbal_el_deg: float = 0.5
    roll_deg: float = 5.0
    pitch_deg: float = 5.0
    yaw_deg: float = 5.0
    north_m: float = 5.0
    east_m: float = 5.0
    altitude_m: float = 8.0
    pixel_x: float = 5.0
    pixel_y: float = 5.0

    def __post_init__(self) -> None:
        _check_finite(self)
        bad = [f.name for f in fields(self) if not getattr(self, f.name) > 0]
        if bad:
            raise ValueError(f"uncertainties must be positive, got {', '.join(f'{b}={getattr(self, b)}' for b in bad)}")

    def vector(self) -> np.ndarray:
        """(10,) bounds in SOURCES order."""
        return np.array([getattr(self, s.field) for s in SOURCES], dtype=float)


def _check_finite(obj) -> None:
    bad = [f.name for f in fields(obj) if not np.isfinite(float(getattr(obj, f.name)))]
    if bad:
        raise ValueError(f"{type(obj).__name__}: non-finite value for {', '.join(bad)}")


@dataclass(frozen=True)
class Partial:
    """Estimated |dF/d source| of Table 4.3 for one source."""

    name: str
    unit: str
    uncertainty: float  # U (deg, m or px)
    slope: float  # least-squares slope of error vs |delta| over -U..+U
    sp: float  # sequential perturbation: (|dF(+U)| + |dF(-U)|) / (2 U)
    slope_plus: float  # slope over 0..+U only
    slope_minus: float  # slope over -U..0 only
    error_plus_m: float  # horizontal error at +U
    error_minus_m: float  # horizontal error at -U


@dataclass(frozen=True)
class MonteCarloResult:
    """Joint propagation with sigma = U / 2 per source."""

    samples: int  # draws requested
    valid: int  # draws whose ray met the ground (the others are excluded)
    seed: int
    coverage: float  # e.g. 0.95
    r95_m: float  # coverage-quantile of the horizontal error radius
    rms_m: float  # sqrt(mean squared horizontal error)
    bias_ne_m: np.ndarray  # (2,) mean error (north, east), from the nonlinearity
    alone_ms_m2: dict[str, float]  # mean squared error with only that source perturbed
    alone_r95_m: dict[str, float]  # 95% radius with only that source perturbed
    shares: dict[str, float]  # alone_ms / sum(alone_ms)


@dataclass(frozen=True)
class SensitivityStudy:
    """Everything chapter 4 reports, plus the Monte Carlo extension."""

    nominal: Nominal
    uncertainty: Uncertainty
    target_ne_m: np.ndarray  # (2,) nominal target estimate (north, east)
    lam_m: float  # image depth at the nominal
    partials: tuple[Partial, ...]
    gamma_slope_m: float
    gamma_sp_m: float
    monte_carlo: MonteCarloResult
    linearised_r95_m: float  # r95 of the linearised Gaussian (numeric Jacobian)
    jacobian: np.ndarray  # (2, 10) d(north, east)/d source at the nominal

    def partial(self, name: str) -> Partial:
        for p in self.partials:
            if p.name == name:
                return p
        raise KeyError(f"no partial {name!r}; valid: {', '.join(SOURCE_NAMES)}")


# --- evaluation ----------------------------------------------------------------------


def locate(values: np.ndarray, nominal: Nominal = Nominal()):
    """Geolocation for rows of source values (N, 10) in SOURCES order (deg, m, px)."""
    x = np.asarray(values, dtype=float)
    if x.ndim != 2 or x.shape[1] != len(SOURCES):
        raise ValueError(f"values must have shape (N, {len(SOURCES)}), got {x.shape}")
    pixel_xy = x[:, 8:10]
    pos_ned_m = np.stack([x[:, 5], x[:, 6], -x[:, 7]], axis=-1)
    att_rad = np.deg2rad(x[:, 2:5])
    gimbal_rad = np.deg2rad(x[:, 0:2])
    return geolocate(pixel_xy, pos_ned_m, att_rad, gimbal_rad, intrinsics=nominal.intrinsics)


def nominal_target(nominal: Nominal = Nominal()) -> tuple[np.ndarray, float]:
    """(north, east) target estimate (m) and lambda (m) at the nominal; ValueError if the ray misses."""
    g = locate(nominal.vector()[None], nominal)
    status = RayStatus(int(g.status[0]))
    if status != RayStatus.OK:
        why = {
            RayStatus.SKY: (
                "the line of sight points at or above the horizon (increase gimbal_el_deg to look further down, or change the attitude)"
            ),
            RayStatus.BELOW_GROUND: "the camera is at or below the ground (altitude_m must be > 0)",
            RayStatus.NON_FINITE: "an input is not finite",
        }[status]
        raise ValueError(f"at the nominal conditions the ray misses the ground: {why} ({status.name})")
    return g.target_ned_m[0, :2].copy(), float(g.lam_m[0])


def _errors(values: np.ndarray, nominal: Nominal, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal error vectors (N, 2) from p0 and the validity mask (N,)."""
    g = locate(values, nominal)
    return g.target_ned_m[:, :2] - p0, g.valid


def partials(nominal: Nominal = Nominal(), uncertainty: Uncertainty = Uncertainty(), n_grid: int = 101) -> tuple[Partial, ...]:
    """Slope-method and sequential-perturbation partials of every source (Table 4.3)."""
    if n_grid < 3 or n_grid % 2 == 0:
        raise ValueError(f"n_grid must be odd and >= 3 (it includes 0 and +-U), got {n_grid}")
    p0, _ = nominal_target(nominal)
    x0, U = nominal.vector(), uncertainty.vector()
    k = len(SOURCES)
    frac = np.linspace(-1.0, 1.0, n_grid)
    delta = frac[None, :] * U[:, None]  # (k, n_grid)
    rows = np.broadcast_to(x0, (k, n_grid, k)).copy()
    rows[np.arange(k), :, np.arange(k)] += delta
    err, ok = _errors(rows.reshape(-1, k), nominal, p0)
    ok = ok.reshape(k, n_grid)
    if not ok.all():
        bad = [SOURCES[i].field for i in np.flatnonzero(~ok.all(axis=1))]
        raise ValueError(f"perturbing {', '.join(bad)} within its uncertainty makes the ray miss the ground")
    e = np.hypot(err[:, 0], err[:, 1]).reshape(k, n_grid)
    ad = np.abs(delta)
    plus, minus = frac >= 0, frac <= 0

    def through_origin(mask: np.ndarray) -> np.ndarray:
        return (ad[:, mask] * e[:, mask]).sum(1) / (ad[:, mask] ** 2).sum(1)

    slope, slope_p, slope_m = through_origin(np.ones(n_grid, bool)), through_origin(plus), through_origin(minus)
    sp = (e[:, -1] + e[:, 0]) / (2.0 * U)  # Moffat: mean absolute change over +-U, divided by U
    return tuple(
        Partial(s.name, s.unit, float(U[i]), float(slope[i]), float(sp[i]), float(slope_p[i]), float(slope_m[i]),
                float(e[i, -1]), float(e[i, 0]))
        for i, s in enumerate(SOURCES)
    )  # aligned by hand # fmt: skip


def gamma(parts: tuple[Partial, ...], method: str = "slope") -> float:
    """Total expected error Gamma of eq. 4.3 (m) from the ``slope`` or ``sp`` partials."""
    if method not in ("slope", "sp"):
        raise ValueError(f"method must be 'slope' or 'sp', got {method!r}")
    return float(np.sqrt(sum((getattr(p, method) * p.uncertainty) ** 2 for p in parts)))


def jacobian(nominal: Nominal = Nominal(), step: float = 1e-4) -> np.ndarray:
    """(2, 10) d(north, east)/d source at the nominal, central differences (m per deg/m/px)."""
    p0, _ = nominal_target(nominal)
    x0 = nominal.vector()
    k = len(SOURCES)
    rows = np.concatenate([x0 + step * np.eye(k), x0 - step * np.eye(k)])
    err, ok = _errors(rows, nominal, p0)
    if not ok.all():
        raise ValueError("the ray misses the ground next to the nominal; the Jacobian is undefined")
    return ((err[:k] - err[k:]) / (2.0 * step)).T


def gaussian_radius_quantile(cov: np.ndarray, coverage: float = 0.95) -> float:
    """Radius R with P(|e| <= R) = coverage for e ~ N(0, cov), cov (2, 2) (m).

    Uses P(|e| <= R) = 1 / (2 pi sqrt(l1 l2)) int_0^2pi (1 - exp(-R^2 m / 2)) / m dtheta,
    m = cos^2/l1 + sin^2/l2 (polar integral, trapezoid rule, exact for this
    smooth periodic integrand), then bisection.
    """
    if not 0.0 < coverage < 1.0:
        raise ValueError(f"coverage must be in (0, 1), got {coverage}")
    l2, l1 = np.clip(np.linalg.eigvalsh(np.asarray(cov, float)), 0.0, None)
    if l1 <= 0.0:
        return 0.0
    if l2 < 1e-12 * l1:  # degenerate: a 1-D normal
        return float(np.sqrt(l1) * NormalDist().inv_cdf(0.5 + coverage / 2.0))
    theta = np.linspace(0.0, 2.0 * np.pi, 512, endpoint=False)
    m = np.cos(theta) ** 2 / l1 + np.sin(theta) ** 2 / l2

    def cdf(r: float) -> float:
        return float(np.mean((1.0 - np.exp(-0.5 * r * r * m)) / m) / np.sqrt(l1 * l2))

    lo, hi = 0.0, 10.0 * np.sqrt(l1)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cdf(mid) < coverage else (lo, mid)
        if hi - lo < 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


def linearised_r95(nominal: Nominal = Nominal(), uncertainty: Uncertainty = Uncertainty(), coverage: float = 0.95,
                   sigma_per_bound: float = 0.5) -> float:  # aligned by hand # fmt: skip
    """r95 of the first-order error covariance J diag(sigma^2) J^T, sigma = U * sigma_per_bound (m)."""
    J = jacobian(nominal)
    sigma = uncertainty.vector() * sigma_per_bound
    return gaussian_radius_quantile(J @ np.diag(sigma**2) @ J.T, coverage)


def monte_carlo(
    nominal: Nominal = Nominal(),
    uncertainty: Uncertainty = Uncertainty(),
    samples: int = 100_000,
    seed: int = 0,
    coverage: float = 0.95,
    sigma_per_bound: float = 0.5,
) -> MonteCarloResult:
    """Joint and one-at-a-time propagation of independent normal errors, sigma = U * sigma_per_bound.

    The one-at-a-time runs reuse the joint run's normal draws (common random
    numbers), so shares and the joint result are comparable sample by sample.
    Draws whose ray misses the ground are excluded and counted.
    """
    if int(samples) != samples or samples < 2:
        raise ValueError(f"samples must be a whole number >= 2, got {samples!r}")
    if not 0.0 < coverage < 1.0:
        raise ValueError(f"coverage must be in (0, 1), got {coverage}")
    samples = int(samples)
    p0, _ = nominal_target(nominal)
    x0 = nominal.vector()
    sigma = uncertainty.vector() * sigma_per_bound
    z = np.random.default_rng(seed).standard_normal((samples, len(SOURCES)))
    err, ok = _errors(x0 + z * sigma, nominal, p0)
    if not ok.any():
        raise ValueError("no Monte Carlo draw met the ground")
    r = np.hypot(err[ok, 0], err[ok, 1])
    alone_ms, alone_r95 = {}, {}
    for i, s in enumerate(SOURCES):
        rows = np.broadcast_to(x0, (samples, len(SOURCES))).copy()
        rows[:, i] += z[:, i] * sigma[i]
        e_i, ok_i = _errors(rows, nominal, p0)
        r_i = np.hypot(e_i[ok_i, 0], e_i[ok_i, 1])
        alone_ms[s.name] = float(np.mean(r_i**2))
        alone_r95[s.name] = float(np.quantile(r_i, coverage))
    total = sum(alone_ms.values())
    return MonteCarloResult(
        samples=samples,
        valid=int(ok.sum()),
        seed=int(seed),
        coverage=float(coverage),
        r95_m=float(np.quantile(r, coverage)),
        rms_m=float(np.sqrt(np.mean(r**2))),
        bias_ne_m=err[ok].mean(axis=0),
        alone_ms_m2=alone_ms,
        alone_r95_m=alone_r95,
        shares={k: v / total for k, v in alone_ms.items()},
    )


def run_study(
    nominal: Nominal = Nominal(),
    uncertainty: Uncertainty = Uncertainty(),
    samples: int = 100_000,
    seed: int = 0,
    n_grid: int = 101,
) -> SensitivityStudy:
    """The whole chapter-4 study at ``nominal`` with bounds ``uncertainty``."""
    p0, lam = nominal_target(nominal)
    parts = partials(nominal, uncertainty, n_grid)
    return SensitivityStudy(
        nominal=nominal,
        uncertainty=uncertainty,
        target_ne_m=p0,
        lam_m=lam,
        partials=parts,
        gamma_slope_m=gamma(parts, "slope"),
        gamma_sp_m=gamma(parts, "sp"),
        monte_carlo=monte_carlo(nominal, uncertainty, samples, seed),
        linearised_r95_m=linearised_r95(nominal, uncertainty),
        jacobian=jacobian(nominal),
    )
