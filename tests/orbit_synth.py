"""Synthetic orbits for the estimator tests (not a test module).

A UAV flies a circular orbit of radius ``radius_m`` at ``alt_m`` around a (possibly moving)
target at airspeed ``speed_mps`` in a coordinated turn (roll = atan(V^2 / (g R)), positive in a
clockwise = right turn seen from above), the gimbal pointed at the target by ``look_at_gimbal``
with the TRUE attitude, so the true pixel is ``project`` of the truth with the true telemetry.
The telemetry the estimator receives may carry constant biases (reported = true + bias) and
white noise; all randomness comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from localization.estimators.base import Observation, observation_from
from localization.geometry import CameraIntrinsics, MountGeometry, look_at_gimbal, project

G = 9.80665
K = CameraIntrinsics()
MOUNT = MountGeometry()


@dataclass(frozen=True)
class Tel:
    """A TelemetryLike record; the fields after ``course_rad`` are what a sensor-model record adds (the
    consider covariances read them), at their "not known" defaults unless given."""

    t_s: float
    pos_ned_m: np.ndarray
    att_rad: np.ndarray
    gimbal_rad: np.ndarray
    course_rad: float
    dynamic: bool = False
    gps_fix_t_s: float = math.nan
    gps_vel_ne_mps: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    airspeed_mps: float = math.nan


@dataclass(frozen=True)
class Truth:
    """True states per frame: t (N,), uav (N, 3), att (N, 3), gimbal (N, 2), target (N, 3), pixel (N, 2)."""

    t: np.ndarray
    uav: np.ndarray
    att: np.ndarray
    gimbal: np.ndarray
    target: np.ndarray
    pixel: np.ndarray


def orbit_truth(
    duration_s,
    *,
    direction=+1,
    rate_hz=5.0,
    radius_m=50.0,
    alt_m=60.0,
    speed_mps=13.0,
    pitch_deg=2.0,
    target0=(0.0, 0.0, 0.0),
    target_vel=(0.0, 0.0),
    t0=0.0,
    phase0=0.0,
    wander_m=0.0,
) -> Truth:
    """``direction`` +1 clockwise (right turn), -1 counter-clockwise. ``wander_m``: the gimbal points at
    target + wander_m (sin(0.37 t + 1), sin(0.23 t + 2), 0) instead of the target (tracking error),
    so the target wanders over the image (about +-90 px per 5 m)."""
    t = t0 + np.arange(int(round(duration_s * rate_hz))) / rate_hz
    tgt = np.asarray(target0, float) + np.c_[np.outer(t, target_vel), np.zeros_like(t)]
    beta = phase0 + direction * speed_mps / radius_m * (t - t0)  # bearing of the UAV from the target
    uav = np.c_[tgt[:, 0] + radius_m * np.cos(beta), tgt[:, 1] + radius_m * np.sin(beta), np.full_like(t, -alt_m)]
    roll = direction * np.arctan(speed_mps**2 / (G * radius_m))
    heading = beta + direction * np.pi / 2
    att = np.c_[np.full_like(t, roll), np.full_like(t, np.deg2rad(pitch_deg)), heading]
    look = tgt + wander_m * np.c_[np.sin(0.37 * t + 1.0), np.sin(0.23 * t + 2.0), np.zeros_like(t)]
    gim = look_at_gimbal(look, uav, att, MOUNT)
    pix = project(tgt, uav, att, gim, K, MOUNT).pixel_xy
    return Truth(t, uav, att, gim, tgt, pix)


def concat(*truths: Truth) -> Truth:
    return Truth(*(np.concatenate([getattr(tr, f) for tr in truths]) for f in Truth.__dataclass_fields__))


BIAS_NAMES = ("roll", "pitch", "heading", "az", "el", "alt")


def observations(
    truth: Truth,
    rng: np.random.Generator | None = None,
    *,
    bias=None,
    pixel_sigma=0.0,
    att_sigma_deg=0.0,
    pos_sigma_m=0.0,
    ground_down_m=0.0,
) -> list[Observation]:
    """Observations with reported = true + bias + noise. ``bias``: dict of BIAS_NAMES (deg, alt in m)."""
    bias = dict(bias or {})
    unknown = set(bias) - set(BIAS_NAMES)
    if unknown:
        raise ValueError(f"unknown bias names {unknown}")
    n = truth.t.shape[0]
    b_att = np.deg2rad([bias.get("roll", 0.0), bias.get("pitch", 0.0), bias.get("heading", 0.0)])
    b_gim = np.deg2rad([bias.get("az", 0.0), bias.get("el", 0.0)])
    pos = truth.uav.copy()
    pos[:, 2] -= bias.get("alt", 0.0)  # reported altitude = true + b_alt
    att = truth.att + b_att
    gim = truth.gimbal + b_gim
    pix = truth.pixel.copy()
    if rng is not None:
        pix += rng.normal(0.0, pixel_sigma, pix.shape)
        att += np.deg2rad(att_sigma_deg) * rng.normal(size=att.shape)
        pos += rng.normal(0.0, pos_sigma_m, pos.shape)
    out = []
    for i in range(n):
        tel = Tel(float(truth.t[i]), pos[i], att[i], gim[i], float(att[i, 2]))
        out.append(observation_from(float(truth.t[i]), pix[i], tel, K, MOUNT, ground_down_m=ground_down_m))
    return out
