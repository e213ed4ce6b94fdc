"""The geolocator role (:class:`sim.roles.Geolocator`): pixel -> line of sight -> point on the ground the
station knows.

The ground station calls :meth:`Geolocator.locate` for every detected pixel, with the
telemetry it received; a user replaces the geolocator as they replace an estimator
(``GroundStation(..., geolocator=...)``, or :func:`sim.world.build`'s ``geolocator``
argument). Two ship:

- :class:`FlatGeolocator`: the thesis's chain (eqs. 3.9-3.14), the ground a plane at the
  home altitude (down = 0);
- :class:`TerrainGeolocator`: the same ray, intersected with the operator's height map
  (``localization.ground: terrain``); a ray that leaves the map is ``ray_status`` 4
  (LEFT_MAP) and never used. ``lam_m`` stays the image depth along the optical axis
  (camera z), as in eq. 3.14: the range along the ray times the cosine of the pixel's
  off-axis angle.
"""

from __future__ import annotations

import numpy as np

from localization.geometry import CameraIntrinsics, Geolocation, MountGeometry, geolocate
from localization.terrain import HeightGrid, TerrainStatus, intersect_ray
from sim.sensors.telemetry import TelemetryRecord


class FlatGeolocator:
    """Thesis eqs. 3.9-3.14 with the ground plane at down = 0."""

    reports_down = False

    def __init__(self, intrinsics: CameraIntrinsics, mount: MountGeometry):
        self.intr, self.mount = intrinsics, mount

    def locate(self, pixel_xy, tel: TelemetryRecord) -> Geolocation:
        return geolocate(pixel_xy, tel.pos_ned_m, tel.att_rad, tel.gimbal_rad, self.intr, self.mount)

    def on_ground(self, ne_m) -> np.ndarray:
        return np.array([ne_m[0], ne_m[1], 0.0])


class TerrainGeolocator(FlatGeolocator):
    """The thesis's line of sight, met with the height map ``ground_map`` (the operator's, with its errors)."""

    reports_down = True

    def __init__(self, intrinsics: CameraIntrinsics, mount: MountGeometry, ground_map: HeightGrid):
        super().__init__(intrinsics, mount)
        self.ground_map = ground_map

    def locate(self, pixel_xy, tel: TelemetryRecord) -> Geolocation:
        return terrain_geolocation(super().locate(pixel_xy, tel), self.ground_map)

    def on_ground(self, ne_m) -> np.ndarray:
        """The map's height under ``ne_m``, clamped to its edge."""
        return np.array([ne_m[0], ne_m[1], -float(self.ground_map.height_m(ne_m[0], ne_m[1], clamp=True))])


def terrain_geolocation(geo: Geolocation, ground_map: HeightGrid) -> Geolocation:
    """``geo`` (flat-ground, one or more rows) with its points replaced by the first crossing of each
    line of sight with ``ground_map``. ``lam_m`` is the depth along the optical axis (the
    unscaled point is at unit depth); ``status`` holds :class:`TerrainStatus` codes."""
    ray = geo.unscaled_ned_m - geo.camera_ned_m
    hit = intersect_ray(ground_map, geo.camera_ned_m, ray)
    with np.errstate(invalid="ignore", divide="ignore"):
        lam = hit.range_m / np.linalg.norm(ray, axis=1)
    ok = hit.status == TerrainStatus.OK
    return Geolocation(
        target_ned_m=np.where(ok[:, None], hit.point_ned_m, np.nan), lam_m=np.where(ok, lam, np.nan),
        camera_ned_m=geo.camera_ned_m, unscaled_ned_m=geo.unscaled_ned_m, status=hit.status.astype(np.int8),
    )  # aligned by hand # fmt: skip
