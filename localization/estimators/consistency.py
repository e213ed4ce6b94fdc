"""Filter-consistency statistics: NEES, its chi-square acceptance band, Mahalanobis distance.

An estimator whose reported covariance P is honest makes the normalised
estimation error squared (NEES) ``e^T P^-1 e`` of its error ``e`` (k,) a chi-square
variable with k degrees of freedom, so its mean over runs is k. Averaged over
``n_runs`` independent runs, ``n_runs * mean(NEES)`` is chi-square with
``n_runs * k`` dof (Bar-Shalom, Li & Kirubarajan 2001, 5.4.2); :func:`chi2_band`
gives the two-sided interval for the mean.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2 as _chi2


def mahalanobis2(innovation, S) -> float | np.ndarray:
    """Squared Mahalanobis distance ``nu^T S^-1 nu``.

    ``innovation`` (k,) or (N, k); ``S`` (k, k) or (N, k, k), symmetric positive definite.
    Returns a float for one vector, an (N,) array for a batch. Uses a linear solve, never an inverse.
    """
    nu = np.asarray(innovation, dtype=float)
    S = np.asarray(S, dtype=float)
    single = nu.ndim == 1
    nu_b = nu[None] if single else nu
    S_b = S[None] if S.ndim == 2 else S
    if nu_b.ndim != 2 or S_b.shape[-2:] != (nu_b.shape[1], nu_b.shape[1]):
        raise ValueError(
            f"mahalanobis2: innovation {nu.shape} and S {S.shape} do not fit; pass innovation (k,) or (N, k) and S (k, k) or (N, k, k)"
        )
    S_b = np.broadcast_to(S_b, (nu_b.shape[0],) + S_b.shape[-2:])
    x = np.linalg.solve(S_b, nu_b[..., None])[..., 0]  # S^-1 nu
    d2 = np.einsum("ni,ni->n", nu_b, x)  # nu^T S^-1 nu
    return float(d2[0]) if single else d2


def nees(errors, covariances) -> np.ndarray:
    """Normalised estimation error squared ``e_i^T P_i^-1 e_i``: (N,).

    ``errors`` (N, k) estimate minus truth (m); ``covariances`` (N, k, k) the estimator's reported
    covariance (m^2) for each error.
    """
    e = np.asarray(errors, dtype=float)
    P = np.asarray(covariances, dtype=float)
    if e.ndim != 2 or P.shape != (e.shape[0], e.shape[1], e.shape[1]):
        raise ValueError(f"nees needs errors (N, k) and covariances (N, k, k), got {e.shape} and {P.shape}")
    return np.asarray(mahalanobis2(e, P))


def chi2_band(dof: int, n_runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided ``confidence`` interval of the mean NEES over ``n_runs`` runs of a ``dof``-dim error.

    ``n_runs * mean_NEES ~ chi2(n_runs * dof)``, so the band is
    ``chi2.ppf([(1 - c)/2, (1 + c)/2], n_runs dof) / n_runs``; e.g. dof 2, 30 runs, 95 %:
    (1.35, 2.78). A consistent estimator's mean NEES falls in it with probability ``confidence``.
    """
    if int(dof) != dof or dof < 1:
        raise ValueError(f"dof must be a positive whole number, got {dof!r}")
    if int(n_runs) != n_runs or n_runs < 1:
        raise ValueError(f"n_runs must be a positive whole number, got {n_runs!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    a = (1.0 - confidence) / 2.0
    n = int(dof) * int(n_runs)
    return float(_chi2.ppf(a, n) / n_runs), float(_chi2.ppf(1.0 - a, n) / n_runs)
