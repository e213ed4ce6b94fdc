"""Rerun recording of a run: truth against estimates, on the timeline ``sim_time``.

:class:`Recorder` writes one ``.rrd`` file through its own
``rr.RecordingStream`` (never the global one) with a default blueprint: the
3D world, the camera image with the detection, and time-series plots. Every
``log_*`` method takes ``t_s``, the sim time, set as a duration on the
timeline ``sim_time``. The wall-clock ``log_time`` timeline is disabled so
that a seed gives the same recording content.

Entity paths (world is NED, logged with ``ViewCoordinates.FRD``: x north
"forward", y east "right", z down):

- ``world/terrain`` (static): the scene's terrain mesh with its vertex
  colours, or a height-shaded mesh, or a flat quad.
- ``world/scene/<name>`` (static): the scene objects (trees, car, building,
  tarp, ...) as vertex-coloured meshes, when given.
- ``world/localization``: what the run is about, drawn larger than the raw
  cloud and listed first by the default blueprint:
  ``world/localization/truth``: the true target point (static; a moving
  target's: where it is at the time cursor), with a vertical pin
  ``world/localization/truth/pin`` that stands above the raw cloud;
  ``world/localization/estimators/<name>``: each estimator's current estimate
  (label on hover only), ``.../<name>/ellipse95``: its 95 % horizontal ellipse
  when a covariance is given.
- ``world/target/cloth`` (static): the cloth (the scene's draped target mesh,
  or the quad of its corners); a moving target's ``world/target/track`` (a
  segment every ``path_dt_s``) and ``world/target/start`` (static).
- ``world/uav``: UAV position marker (no transform, so that its children
  stay in world coordinates); ``world/uav/body``: body pose (Transform3D)
  with axes and a flying-wing outline; ``world/uav/path``: trail, one
  segment every ``path_dt_s``, shown over the last ``trail_s`` seconds.
- ``world/uav/camera``: camera pose (Transform3D, in world coordinates) +
  Pinhole (RDF axes) + Image every ``image_every_n``-th frame;
  ``world/uav/camera/detection``: detected pixel (Points2D, empty when none).
- ``world/raw/used``: one point per raw sample that entered the filters,
  where the geolocation put it (its own down: the flat ground's datum, or the
  ground station's map with ``localization.ground: terrain``);
  ``world/raw/rejected``: one per sample that did not (gimbal settling,
  crosswind leg); both shown up to the time cursor.
- ``world/orbit``: orbit circle at the flight altitude, and
  ``world/orbit/ground``: its projection on the terrain (logged only when
  they change).
- ``plots/airspeed_mps``, ``plots/altitude_m``, ``plots/wind/{north,east,down}``,
  ``plots/gimbal/{az,el}_{cmd,}deg``, ``plots/error_m/raw``,
  ``plots/error_m/<filter>``, ``plots/lambda_m``.
- ``events``: TextLog (mode changes).
- ``map/...`` (only with ``home_lat_lon_alt``): GeoPoints on a map view:
  ``map/uav`` (current position), ``map/uav/track`` (every ``path_dt_s``,
  shown up to the cursor), ``map/localization/truth``,
  ``map/localization/estimators/<name>`` and ``map/raw``.

The default blueprint's 3D eye frames the orbit (centre, radius, altitude
from ``view_orbit`` or the first :meth:`Recorder.log_orbit`, else the target
+- 100 m), and a moving target's whole track (:meth:`Recorder.log_target_motion`):
the file is opened, and the blueprint written, at the first timed log call;
what is logged before that is buffered.
"""

from __future__ import annotations

from collections import deque

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

TIMELINE = "sim_time"

# Thesis camera axes (x_c up in the image, y_c right, z_c optical axis) from
# rerun's RDF camera axes (x right, y down, z forward): columns are the RDF
# axes written in thesis camera coordinates.
R_THESIS_CAM_FROM_RDF = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

_PALETTE = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (23, 190, 207),
    (188, 189, 34),
]
_RAW_COLOR = (255, 200, 0)  # used raw samples: bright amber, visible on grass at the default zoom
_REJECTED_COLOR = (0, 230, 255)  # samples the filters did not take: cyan
_RAW_PLOT_COLOR = (127, 127, 127)
_TRUTH_COLOR = (255, 0, 0)
_UAV_COLOR = (30, 30, 30)
# The raw cloud small, the truth and the estimates larger, so that they stand out of it.
RAW_RADIUS_M = 0.9
REJECTED_RADIUS_M = 0.7
ESTIMATE_RADIUS_M = 2.5
TRUTH_RADIUS_M = 2.5
TRUTH_PIN_M = 15.0  # the truth's pin: a vertical line this high above it
ORBIT_GROUND_LIFT_M = 0.3
# A terrain with relief is drawn see-through: a flat-ground geolocation puts its points under a hill
# (at the datum, down 0), and they stay visible there.
RELIEF_TERRAIN_ALPHA = 150  # the orbit's ground projection, this far above the terrain (no z-fighting)
# The entities the default 3D view lists first (the truth and the estimates) and the raw cloud.
LOCALIZATION = "world/localization"
RAW_USED, RAW_REJECTED = "world/raw/used", "world/raw/rejected"
CHI2_2DOF_95 = 5.991  # chi-square quantile, 2 degrees of freedom, 95 %

# Flying-wing outline in body axes (x nose, y right wing, z down), metres (Zagi-sized).
_WING_VERTICES = np.array([[0.35, 0.0, 0.0], [-0.35, -0.6, 0.0], [-0.2, 0.0, 0.0], [-0.35, 0.6, 0.0], [-0.3, 0.0, -0.15]])
_WING_TRIANGLES = np.array([[0, 1, 2], [0, 2, 3], [0, 2, 4]], dtype=np.uint32)


@dataclass(frozen=True)
class CameraIntrinsicsPx:
    """(fx, fy, ox, oy, width, height) in pixels, in the thesis's image convention (x right, y down)."""

    fx: float
    fy: float
    ox: float
    oy: float
    width: int
    height: int


def _intrinsics_tuple(intrinsics: Any) -> tuple[float, float, float, float, int, int]:
    """Accept a 6-sequence, a :class:`CameraIntrinsicsPx` or ``localization.geometry.CameraIntrinsics``."""
    if hasattr(intrinsics, "fx_px"):
        return (
            float(intrinsics.fx_px),
            float(intrinsics.fy_px),
            float(intrinsics.ox_px),
            float(intrinsics.oy_px),
            int(intrinsics.width_px),
            int(intrinsics.height_px),
        )
    if isinstance(intrinsics, CameraIntrinsicsPx):
        i = intrinsics
        return (float(i.fx), float(i.fy), float(i.ox), float(i.oy), int(i.width), int(i.height))
    fx, fy, ox, oy, w, h = intrinsics
    return (float(fx), float(fy), float(ox), float(oy), int(w), int(h))


def orbit_eye(
    center_ne_m, radius_m: float, altitude_m: float, ground_down_m: float = 0.0, bearing_deg: float = 200.0, elevation_deg: float = 35.0
) -> tuple[np.ndarray, np.ndarray]:
    """(eye position, look target), NED m, from which the orbit fills most of a 3D view.

    The eye looks at the point between the orbit centre on the ground and the
    orbit, from ``bearing_deg`` (true, seen from the centre) and
    ``elevation_deg`` above the horizon, at 2.6 orbit radii (about 1.3 orbit
    diameters across a ~60 deg field of view).
    """
    c = np.asarray(center_ne_m, dtype=float).reshape(2)
    r = max(float(radius_m), 10.0)
    target = np.array([c[0], c[1], float(ground_down_m) - 0.4 * float(altitude_m)])
    b, e = math.radians(bearing_deg), math.radians(elevation_deg)
    d = 2.6 * r + 0.5 * float(altitude_m)
    eye = target + d * np.array([math.cos(e) * math.cos(b), math.cos(e) * math.sin(b), -math.sin(e)])
    return eye, target


def default_blueprint(
    trail_s: float = 120.0,
    orbit_center_ne_m=None,
    orbit_radius_m: float | None = None,
    orbit_altitude_m: float | None = None,
    *,
    ground_down_m: float = 0.0,
    map_view: bool = False,
) -> rrb.Blueprint:
    """World 3D view (and map) and event log on the left; camera, error plots and telemetry on the right.

    With an orbit (centre (2,) NE m, radius m, altitude m above the ground) the
    3D eye frames it (:func:`orbit_eye`); without one rerun frames the scene
    bounds. ``map_view``: add a map tab of the ``map`` entities (GeoPoints).

    The 3D view lists ``world/localization`` (the truth and the estimates) first.
    The plots show the flight up to the time cursor, never the time after it
    (:data:`PLOT_TIME`), with their legends in the top right corner, away from
    the first seconds' large errors (:data:`PLOT_LEGEND`); the time panel starts
    collapsed to its controls, so that the views get the height.
    """
    accumulate = rrb.VisibleTimeRanges(
        timeline=TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
    )
    trail = rrb.VisibleTimeRanges(
        timeline=TIMELINE,
        start=rrb.TimeRangeBoundary.cursor_relative(seconds=-float(trail_s)),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    eye = None
    if orbit_center_ne_m is not None and orbit_radius_m is not None:
        position, look = orbit_eye(orbit_center_ne_m, orbit_radius_m, orbit_altitude_m or 0.0, ground_down_m)
        eye = rrb.EyeControls3D(position=position, look_target=look, eye_up=[0.0, 0.0, -1.0])
    world = rrb.Spatial3DView(
        origin="world",
        contents=WORLD_CONTENTS,
        name="World (NED)",
        overrides={RAW_USED: accumulate, RAW_REJECTED: accumulate, "world/uav/path": trail},
        eye_controls=eye,
    )
    left = world
    if map_view:
        geo = rrb.MapView(
            origin="map",
            contents=MAP_CONTENTS,
            name="Map",
            overrides={"map/uav/track": trail, "map/raw": accumulate},
            zoom=17.0,
        )
        left = rrb.Tabs(world, geo)
    camera = rrb.Spatial2DView(origin="world/uav/camera", name="Camera")

    def plot(origin: str, name: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin=origin, name=name, plot_legend=rrb.PlotLegend(PLOT_LEGEND), time_ranges=PLOT_TIME)

    errors = plot("plots/error_m", "Localization error (m)")
    telemetry = rrb.Tabs(
        plot("plots/gimbal", "Gimbal (deg)"),
        plot("plots/lambda_m", "Lambda (m)"),
        plot("plots/altitude_m", "Altitude (m)"),
        plot("plots/airspeed_mps", "Airspeed (m/s)"),
        plot("plots/wind", "Wind (m/s)"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(left, rrb.TextLogView(origin="events", name="Events"), row_shares=[5, 1]),
            rrb.Vertical(camera, errors, telemetry, row_shares=[5, 4, 3]),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        collapse_panels=True,
    )


# The World view's contents, the truth and the estimates first; the map's likewise.
WORLD_CONTENTS = ["+ world/localization/**", "+ world/**"]
MAP_CONTENTS = ["+ map/localization/**", "+ map/**"]
# The plots: the flight up to the time cursor (no time after it), the legend in the top right corner.
PLOT_TIME = rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative())
PLOT_LEGEND = rrb.Corner2D.RightTop


def ellipse_points(center_ne_m, cov, chi2: float = CHI2_2DOF_95, n: int = 49) -> np.ndarray | None:
    """(n, 2) NE points of the ``chi2`` contour of a 2x2 (or the NE block of a 3x3) covariance, m^2; None if
    the covariance is not finite and positive semi-definite (:func:`_drawable`)."""
    P = _drawable(cov)
    if P is None:
        return None
    w, V = np.linalg.eigh(P)
    return np.asarray(center_ne_m, float).reshape(-1)[:2] + (_unit_circle(n) * np.sqrt(chi2 * np.clip(w, 0.0, None))) @ V.T


def _unit_circle(n: int) -> np.ndarray:
    """(n, 2) cos, sin of n angles 0..2 pi (the same points every call: built once)."""
    unit = _UNIT_CIRCLES.get(n)
    if unit is None:
        a = np.linspace(0.0, 2.0 * np.pi, n)
        unit = _UNIT_CIRCLES[n] = np.stack([np.cos(a), np.sin(a)], 1)
        unit.flags.writeable = False
    return unit


_UNIT_CIRCLES: dict[int, np.ndarray] = {}
_ORBIT_COLOR = (0, 160, 255)
_ORBIT_GROUND_COLOR = (0, 110, 190)


def _pin_strip(truth: np.ndarray) -> np.ndarray:
    """The truth's pin: from the point straight up (-down) by :data:`TRUTH_PIN_M`."""
    return np.stack([truth, truth - np.array([0.0, 0.0, TRUTH_PIN_M])])


def _truth_points(truth, label: str) -> rr.Points3D:
    """The truth's style (and point, when given)."""
    style = dict(radii=[TRUTH_RADIUS_M], colors=[_TRUTH_COLOR], labels=[label], show_labels=False)
    return rr.Points3D.from_fields(**style) if truth is None else rr.Points3D([truth], **style)


def _truth_pin(truth: np.ndarray) -> rr.LineStrips3D:
    return rr.LineStrips3D([_pin_strip(truth)], radii=0.25, colors=[_TRUTH_COLOR])


def framed_track(track_ne_m, center_ne_m, radius_m: float) -> tuple[tuple[float, float], float]:
    """(centre, radius) of the circle a 3D view frames that holds a target's whole ``track_ne_m`` (N, 2)
    with an orbit of ``radius_m`` about each of its points, and the orbit about ``center_ne_m``."""
    pts = np.vstack([np.asarray(track_ne_m, dtype=float).reshape(-1, 2), np.asarray(center_ne_m, dtype=float).reshape(1, 2)])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c = 0.5 * (lo + hi)
    r = float(np.max(np.hypot(*(pts - c).T))) + float(radius_m)
    return (float(c[0]), float(c[1])), r


class _GeoFrame:
    """NED metres -> (lat, lon) deg about a home, linearised once with pymap3d (error < 1 mm within 2 km)."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        import pymap3d

        self.home = (float(lat_deg), float(lon_deg), float(alt_m))
        d = 100.0
        lat_n, lon_n, _ = pymap3d.ned2geodetic(d, 0.0, 0.0, *self.home)
        lat_e, lon_e, _ = pymap3d.ned2geodetic(0.0, d, 0.0, *self.home)
        self._J = np.array([[lat_n - lat_deg, lat_e - lat_deg], [lon_n - lon_deg, lon_e - lon_deg]]) / d

    def lat_lon(self, ne_m) -> np.ndarray:
        ne = np.asarray(ne_m, dtype=float).reshape(-1)[:2]
        return np.array(self.home[:2]) + self._J @ ne

    def lat_lons(self, ne_m: np.ndarray) -> np.ndarray:
        """(N, 2) :meth:`lat_lon` of (N, 2) NE points."""
        return np.array(self.home[:2]) + np.asarray(ne_m, float) @ self._J.T


def _rgb_u8(rgb) -> np.ndarray:
    c = np.asarray(rgb)
    if c.dtype != np.uint8:
        c = np.clip(np.round(np.asarray(c, float) * (255.0 if c.size and float(np.nanmax(c)) <= 1.0 else 1.0)), 0, 255)
    return c.astype(np.uint8)


def _texture_at(tex: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(V, 3) 0..1: the mean colour of ``tex`` (H, W, 3 uint8, row 0 at v = 1) around each (u, v), over
    blocks about the vertices' spacing (a square grid of them assumed), wrapping outside 0..1 as the
    renderer's texture repeats."""
    import cv2

    h, w = tex.shape[0], tex.shape[1]
    texels_per_sample = max(1, int(min(h, w) / max(np.sqrt(len(uv)), 1.0)))
    hs, ws = max(1, h // texels_per_sample), max(1, w // texels_per_sample)
    small = cv2.resize(np.ascontiguousarray(tex[..., :3]), (ws, hs), interpolation=cv2.INTER_AREA)
    col = np.floor(np.mod(uv[:, 0], 1.0) * ws).astype(np.int64).clip(0, ws - 1)
    row = np.floor((1.0 - np.mod(uv[:, 1], 1.0)) * hs).astype(np.int64).clip(0, hs - 1)
    return small[row, col].astype(np.float64) / 255.0


def _mesh3d(mesh, default_rgb=(160, 160, 160), alpha: int | None = None) -> rr.Mesh3D:
    """A ``MeshData``-like (``positions_ned_m``, ``faces``, ``vertex_rgb`` or ``face_rgb`` 0..1) as ``rr.Mesh3D``.

    Face colours become vertex colours; where faces share vertices, the
    vertices are unshared first. A texture is not carried over as an image: the
    renderer multiplies it with the vertex colours (which then hold only the
    large-scale tint), so here the vertex colours are multiplied by the
    texture's mean colour, and the ground keeps its colour. ``alpha`` (0-255): the
    mesh's opacity (its albedo factor's alpha), None opaque.
    """
    a = 255 if alpha is None else int(alpha)
    tint = {} if alpha is None else {"albedo_factor": (255, 255, 255, a)}
    pos = np.asarray(mesh.positions_ned_m, dtype=np.float32).reshape(-1, 3)
    faces = np.asarray(mesh.faces, dtype=np.uint32).reshape(-1, 3)
    vrgb = getattr(mesh, "vertex_rgb", None)
    tex = getattr(mesh, "texture_rgb", None)
    if vrgb is not None and tex is not None:
        uv = getattr(mesh, "uv", None)
        if getattr(mesh, "texture_repeats", True) or uv is None:
            mean = np.asarray(tex, dtype=np.float64).reshape(-1, 3).mean(axis=0) / 255.0
            vrgb = np.asarray(vrgb, dtype=np.float64).reshape(-1, 3) * mean
        else:  # one image over the mesh (a landscape): its colour around each vertex
            vrgb = np.asarray(vrgb, dtype=np.float64).reshape(-1, 3) * _texture_at(np.asarray(tex), np.asarray(uv, float))
    if vrgb is not None and np.asarray(vrgb).dtype != np.uint8:  # floats are 0..1 (a tint may exceed 1)
        vrgb = np.clip(np.asarray(vrgb, dtype=np.float64), 0.0, 1.0)
    frgb = getattr(mesh, "face_rgb", None)
    if vrgb is not None:
        return rr.Mesh3D(vertex_positions=pos, triangle_indices=faces, vertex_colors=_rgb_u8(vrgb).reshape(-1, 3), **tint)
    if frgb is not None:
        fc = _rgb_u8(frgb).reshape(-1, 3)
        if np.array_equal(faces.reshape(-1), np.arange(faces.size)):  # already unshared (object meshes)
            return rr.Mesh3D(vertex_positions=pos, triangle_indices=faces, vertex_colors=np.repeat(fc, 3, axis=0), **tint)
        p = pos[faces].reshape(-1, 3)
        return rr.Mesh3D(
            vertex_positions=p,
            triangle_indices=np.arange(p.shape[0], dtype=np.uint32).reshape(-1, 3),
            vertex_colors=np.repeat(fc, 3, axis=0),
            **tint,
        )
    return rr.Mesh3D(vertex_positions=pos, triangle_indices=faces, albedo_factor=(*default_rgb, a))


class _ColumnBuffer:
    """Rows of one archetype on one entity, sent with ``send_columns`` in batches.

    One ``RecordingStream.log`` call costs 30-200 us here; a batched row
    costs 1-8 us. Rows keep their own ``sim_time``, so batching changes
    nothing in the recording but the chunking.
    """

    __slots__ = ("archetype", "times", "fields", "lengths", "convert")

    def __init__(self, archetype: type, field_names: tuple[str, ...], variable_length: bool, convert=None) -> None:
        self.archetype = archetype
        self.times: list[float] = []
        self.fields: dict[str, list] = {f: [] for f in field_names}
        self.lengths: list[int] | None = [] if variable_length else None
        self.convert = convert  # field -> f(stacked rows) -> the field's values, at send (fixed-length rows)

    def send(self, rec: rr.RecordingStream, entity: str) -> None:
        if not self.times:
            return
        values = {}
        for name, rows in self.fields.items():
            values[name] = np.concatenate(rows) if self.lengths is not None else np.asarray(rows)
            if self.convert is not None and name in self.convert:
                values[name] = self.convert[name](values[name])
        columns = self.archetype.columns(**values)
        if self.lengths is not None:
            columns = columns.partition(self.lengths)
        rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(self.times))], columns=columns)
        self.times = []
        self.fields = {f: [] for f in self.fields}
        if self.lengths is not None:
            self.lengths = []


class _EllipseBuffer:
    """The 95 % ellipses of one entity as (centre (2,), covariance (2, 2), down) rows, turned into
    :func:`ellipse_points` strips for all of them at once when sent (one batched eigen-decomposition
    instead of one per row; the same rings). Rows whose covariance :func:`ellipse_points` would refuse
    are not added (:func:`_drawable`)."""

    __slots__ = ("times", "centres", "covs", "downs")

    def __init__(self) -> None:
        self.times: list[float] = []
        self.centres: list = []
        self.covs: list = []
        self.downs: list[float] = []

    def add(self, t_s: float, centre_ne_m: np.ndarray, cov2: np.ndarray, down_m: float) -> None:
        self.times.append(float(t_s))
        self.centres.append(centre_ne_m)
        self.covs.append(cov2)
        self.downs.append(down_m)

    def send(self, rec: rr.RecordingStream, entity: str) -> None:
        if not self.times:
            return
        rings = ellipse_rings(np.asarray(self.centres, float), np.asarray(self.covs, float))  # (n, 49, 2)
        m = rings.shape[1]
        strips = np.concatenate([rings, np.repeat(np.asarray(self.downs, float)[:, None, None], m, axis=1)], axis=2)
        columns = rr.LineStrips3D.columns(strips=strips)  # (n, m, 3): one strip of m points a row
        rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(self.times))], columns=columns)
        self.times, self.centres, self.covs, self.downs = [], [], [], []


def _drawable(cov) -> np.ndarray | None:
    """The symmetrised (2, 2) NE block of a (k, k) ``cov`` (k >= 2) if it is finite and positive semi-definite
    to 1e-9 of its scale (the smaller eigenvalue in closed form), else None: what the ellipses draw."""
    P = np.asarray(cov, dtype=float)
    if P.ndim != 2 or P.shape[0] < 2 or P.shape[0] != P.shape[1]:
        return None
    P = P[:2, :2]
    if not np.all(np.isfinite(P)):
        return None
    P = 0.5 * (P + P.T)
    a, b, d = float(P[0, 0]), float(P[0, 1]), float(P[1, 1])
    half = 0.5 * (a - d)
    r = math.sqrt(half * half + b * b)
    w0, w1 = 0.5 * (a + d) - r, 0.5 * (a + d) + r
    return None if w0 < -1e-9 * max(1.0, abs(w1)) else P


def ellipse_rings(centres_ne_m: np.ndarray, covs: np.ndarray, chi2: float = CHI2_2DOF_95, n: int = 49) -> np.ndarray:
    """(N, n, 2): :func:`ellipse_points` of N centres (N, 2) and symmetric PSD (N, 2, 2) covariances at once."""
    w, V = np.linalg.eigh(covs)
    unit = _unit_circle(n)
    return centres_ne_m[:, None, :] + np.einsum("kj,nj,nij->nki", unit, np.sqrt(chi2 * np.clip(w, 0.0, None)), V)


class Recorder:
    """Writes a run to ``path`` (.rrd) with a default blueprint; see the module docstring for entities.

    ``image_every_n``: log every n-th camera image passed to :meth:`log_camera`
    (the pinhole pose and detection are logged every call). ``jpeg_quality``:
    1-100 to store images as JPEG (via OpenCV), None for raw RGB.
    ``trail_s``: trail length shown in the 3D view; ``path_dt_s``: trail
    segment spacing. ``frustum_m``: drawn image-plane distance of the camera.
    ``uav_scale``: drawing scale of the UAV outline. ``batch_rows``: rows
    buffered per entity before they are written (all are written on close).
    ``home_lat_lon_alt``: geodetic origin (deg, deg, m) of the NED frame; with
    it the ``map`` entities and a map view are recorded. ``view_orbit``:
    (centre (2,) NE m, radius m, altitude m) framed by the default 3D view;
    without it the first :meth:`log_orbit` before any timed row frames it.

    Calls need not come in time order across methods; each row carries its
    own ``t_s``.
    """

    active = True  # a NullRecorder says False: the loop skips building what only a recording needs

    def __init__(
        self,
        path: str | Path,
        *,
        application_id: str = "uavloc",
        recording_id: str | None = None,
        image_every_n: int = 1,
        jpeg_quality: int | None = 80,
        trail_s: float = 120.0,
        path_dt_s: float = 0.5,
        frustum_m: float = 5.0,
        uav_scale: float = 3.0,
        batch_rows: int = 500,
        home_lat_lon_alt: tuple[float, float, float] | None = None,
        view_orbit: tuple | None = None,
    ) -> None:
        if image_every_n < 1:
            raise ValueError(f"image_every_n must be >= 1, got {image_every_n}")
        if jpeg_quality is not None and not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100 or None, got {jpeg_quality}")
        if batch_rows < 1:
            raise ValueError(f"batch_rows must be >= 1, got {batch_rows}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.image_every_n = int(image_every_n)
        self.jpeg_quality = jpeg_quality
        self.path_dt_s = float(path_dt_s)
        self.frustum_m = float(frustum_m)
        self.uav_scale = float(uav_scale)
        self.batch_rows = int(batch_rows)
        self.trail_s = float(trail_s)
        # Chunks are cut by size, never by wall-clock time (rerun's default flush tick), so the same
        # run gives the same file, chunk for chunk, however loaded the machine is.
        batcher = rr.ChunkBatcherConfig(flush_tick=1e9, flush_num_bytes=1 << 20)
        self._rec = rr.RecordingStream(application_id, recording_id=recording_id, batcher_config=batcher)
        self._rec.set_log_time_enabled(False)
        self._saved = False  # the file and its blueprint are opened at the first timed row (see module doc)
        self._view_orbit = (
            None if view_orbit is None else (tuple(np.asarray(view_orbit[0], float).reshape(2)), float(view_orbit[1]), float(view_orbit[2]))
        )
        self._geo: _GeoFrame | None = None
        if home_lat_lon_alt is not None:
            self._geo = _GeoFrame(*home_lat_lon_alt)
        self._target_ne: np.ndarray | None = None
        self._target_track_ne: np.ndarray | None = None  # a moving target's whole track (log_target_motion)
        self._truth_static = False  # world/localization/truth logged as a static point (a stationary target)
        self._terrain_height = None  # the scene's height (north, east) -> m, for the orbit's ground projection
        self._terrain_height_at = None  # the same of one point as a float (the estimates' ground)
        self._last_map_point_t: float | None = None
        self._closed = False
        self._ground_down_m = 0.0
        self._last_path_point: tuple[float, np.ndarray] | None = None
        self._last_target_point: tuple[float, np.ndarray] | None = None
        self._encoder = None  # a one-thread pool for the JPEG encoding, started with the first image
        self._pending_images: deque = deque()  # (t_s, Future of the EncodedImage), in logging order
        self._images_seen = 0
        self._pinhole: tuple | None = None
        self._orbit: tuple | None = None
        self._styled: set[str] = set()
        self._filter_colors: dict[str, tuple[int, int, int]] = {}
        self._buffers: dict[str, _ColumnBuffer] = {}
        self._log_static_styles()

    # ------------------------------------------------------------------ plumbing

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def blueprint(self) -> rrb.Blueprint:
        """The default blueprint for what is known now (orbit, target, home)."""
        if self._view_orbit is not None:
            c, r, h = self._view_orbit
        elif self._target_ne is not None:
            c, r, h = self._target_ne, 60.0, 60.0  # no orbit yet (search): frame the target +- ~150 m
        else:
            c = r = h = None
        if self._target_track_ne is not None and c is not None:  # a moving target: its whole track and the orbit
            c, r = framed_track(self._target_track_ne, c, r)
        return default_blueprint(self.trail_s, c, r, h, ground_down_m=self._ground_down_m, map_view=self._geo is not None)

    def _open_file(self) -> None:
        if not self._saved:
            from sim.output.outdir import disk_full, disk_full_error

            if disk_full(self.path):  # rerun's save waits for ever on a file it cannot write
                raise disk_full_error(self.path, "the recording")
            self._saved = True
            self._rec.save(str(self.path), default_blueprint=self.blueprint())

    def flush(self) -> None:
        """Write all buffered rows (and the images still being encoded) to the file."""
        self._open_file()
        self._log_encoded(wait=True)
        for entity, buf in self._buffers.items():
            buf.send(self._rec, entity)
        try:
            self._rec.flush()
        except RuntimeError as exc:  # rerun's file writer gave up (it logs why: e.g. no space left on device)
            from sim.output.outdir import disk_full, disk_full_error

            if disk_full(self.path):
                raise disk_full_error(self.path, "the recording") from None
            raise OSError(f"the recording {self.path} could not be written: {exc}") from None

    def close(self) -> None:
        """Write buffered rows, flush and finalise the file (footer written); idempotent."""
        if self._closed:
            return
        try:
            self.flush()
        finally:  # closed even when the flush failed (a full disk): nothing is retried for ever
            if self._encoder is not None:
                self._encoder.shutdown(wait=True)
                self._encoder = None
            self._closed = True
            self._rec.disconnect()

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"Recorder for {self.path} is closed")

    def _time(self, t_s: float) -> None:
        self._check_open()
        self._open_file()
        self._rec.set_time(TIMELINE, duration=float(t_s))

    def _row(self, entity: str, archetype: type, t_s: float, variable_length: bool = False, convert=None, **fields) -> None:
        self._open_file()
        buf = self._buffers.get(entity)
        if buf is None:
            buf = self._buffers[entity] = _ColumnBuffer(archetype, tuple(fields), variable_length, convert)
        buf.times.append(float(t_s))
        for name, value in fields.items():
            buf.fields[name].append(value)
        if variable_length:
            buf.lengths.append(len(next(iter(fields.values()))))
        if len(buf.times) >= self.batch_rows:
            buf.send(self._rec, entity)

    def _style(self, entity: str, *archetypes) -> None:
        """Static appearance (names, colours, radii) logged once per entity, applied at all times."""
        if entity not in self._styled:
            self._styled.add(entity)
            self._rec.log(entity, *archetypes, static=True)

    def _scalar(self, entity: str, t_s: float, value: float, color=None) -> None:
        if entity not in self._styled:
            kw: dict[str, Any] = {"names": entity.rsplit("/", 1)[-1]}
            if color is not None:
                kw["colors"] = [color]
            self._style(entity, rr.SeriesLines(**kw))
        self._row(entity, rr.Scalars, t_s, scalars=float(value))

    def _point3(self, entity: str, t_s: float, point: np.ndarray, radius: float, color, label: str | None = None) -> None:
        if entity not in self._styled:
            style = {"radii": [radius], "colors": [color]}
            if label is not None:  # shown on hover only: permanent labels pile up into a blob
                style["labels"] = [label]
                style["show_labels"] = False
            self._style(entity, rr.Points3D.from_fields(**style))
        self._row(entity, rr.Points3D, t_s, positions=point)

    def _geo_point(self, entity: str, t_s: float, ne_m, radius_px: float, color) -> None:
        """A map point (only with a home); radii negative = screen pixels."""
        if self._geo is None:
            return
        if entity not in self._styled:
            self._style(entity, rr.GeoPoints.from_fields(radii=[-float(radius_px)], colors=[color]))
        ne = np.asarray(ne_m, dtype=float).reshape(-1)[:2]
        self._row(entity, rr.GeoPoints, t_s, convert={"positions": self._geo.lat_lons}, positions=ne)  # lat, lon when sent

    def _filter_color(self, name: str) -> tuple[int, int, int]:
        """sim.output.colors' colour of ``name`` among the estimators seen so far, in the order first seen
        (the run's order: the plots and the report colour them the same)."""
        c = self._filter_colors.get(name)
        if c is None:
            from sim.output.colors import estimator_colors

            c = self._filter_colors[name] = estimator_colors([*self._filter_colors, name])[name]
        return c

    def _log_static_styles(self) -> None:
        rec = self._rec
        rec.log("world", rr.ViewCoordinates.FRD, static=True)
        rec.log(
            "world/uav/body",
            rr.Mesh3D(
                vertex_positions=_WING_VERTICES * self.uav_scale,
                triangle_indices=_WING_TRIANGLES,
                albedo_factor=(60, 60, 200, 255),
            ),
            rr.TransformAxes3D(axis_length=1.0 * self.uav_scale),
            static=True,
        )

    # ------------------------------------------------------------------ scene

    def log_scene(self, scene, target_truth_ned_m, home_lat_lon_alt=None) -> None:
        """:meth:`log_static_scene` of a :class:`sim.scene.Scene` as rendered: the terrain with its
        colours, the objects, the cloth (the meshes are built here: a RemoteRecorder sends the scene,
        and its child builds them). The terrain's height is kept for the orbit's ground projection."""
        terrain = getattr(scene, "terrain", None)
        if terrain is not None and hasattr(terrain, "height_m"):
            self._terrain_height = terrain.height_m
            self._terrain_height_at = getattr(terrain, "height_at", None)  # the float path, for one point
        relief = terrain is not None and not bool(getattr(terrain, "is_flat", True))
        self.log_static_scene(
            target_truth_ned_m,
            scene.target.corners_ned_m,
            terrain_mesh=scene.terrain_mesh(with_skirt=False, texel_m=1.0),  # a landscape: its 1 m preview
            object_meshes=scene.object_meshes(),
            target_mesh=scene.target_mesh(),
            home_lat_lon_alt=home_lat_lon_alt,
            terrain_alpha=RELIEF_TERRAIN_ALPHA if relief else None,
        )

    def log_static_scene(
        self,
        target_truth_ned_m,
        target_corners_ned_m=None,
        *,
        terrain_vertices_ned_m=None,
        terrain_faces=None,
        terrain_extent_ne_m: tuple[float, float, float, float] | None = None,
        terrain_mesh=None,
        object_meshes=(),
        target_mesh=None,
        home_lat_lon_alt: tuple[float, float, float] | None = None,
        terrain_alpha: int | None = None,
    ) -> None:
        """Static truth: target point (3,), cloth corners (4, 3), the ground and the scene objects.

        Ground, first that applies: ``terrain_mesh`` (a ``MeshData``, e.g.
        ``scene.terrain_mesh(with_skirt=False)``, drawn with its vertex
        colours), a bare mesh ``terrain_vertices_ned_m`` (N, 3) NED +
        ``terrain_faces`` (M, 3) (shaded by height), else a flat quad at the
        target's down over ``terrain_extent_ne_m`` = (north_min, north_max,
        east_min, east_max), default target +- 150 m. ``object_meshes``:
        ``MeshData`` of the scene objects (``scene.object_meshes()``), one
        entity ``world/scene/<name>`` each. ``target_mesh``: the cloth as
        drawn in the scene (``scene.target_mesh()``), else the quad of
        ``target_corners_ned_m``. ``home_lat_lon_alt``: as for the
        constructor (ignored once the file is open). ``terrain_alpha``: 0-255, the
        ``terrain_mesh``'s opacity (:meth:`log_scene` gives :data:`RELIEF_TERRAIN_ALPHA`
        to a terrain with relief), None opaque. Filter estimates given as (north,
        east) are drawn on the ground under them (:meth:`log_scene`'s terrain, else
        the target's down).
        """
        self._check_open()
        truth = np.asarray(target_truth_ned_m, dtype=float).reshape(3)
        self._ground_down_m = float(truth[2])
        self._target_ne = truth[:2].copy()
        if home_lat_lon_alt is not None and self._geo is None and not self._saved:
            self._geo = _GeoFrame(*home_lat_lon_alt)
        rec = self._rec
        if self._target_track_ne is None:  # a stationary target: the truth is one static point
            self._truth_static = True
            rec.log(f"{LOCALIZATION}/truth", _truth_points(truth, "target (truth)"), static=True)
            rec.log(f"{LOCALIZATION}/truth/pin", _truth_pin(truth), static=True)
        else:  # a moving one: where it started; world/localization/truth follows it (log_target)
            rec.log(
                "world/target/start",
                rr.Points3D(
                    [truth], radii=0.5 * TRUTH_RADIUS_M, colors=[_TRUTH_COLOR], labels=["target at the start (truth)"], show_labels=False
                ),
                static=True,
            )
        if target_mesh is not None:
            rec.log("world/target/cloth", _mesh3d(target_mesh), static=True)
        elif target_corners_ned_m is not None:
            corners = np.asarray(target_corners_ned_m, dtype=float).reshape(4, 3)
            rec.log(
                "world/target/cloth",
                rr.Mesh3D(vertex_positions=corners, triangle_indices=[[0, 1, 2], [0, 2, 3]], albedo_factor=(230, 20, 20, 255)),
                static=True,
            )
        for k, mesh in enumerate(object_meshes or ()):
            name = str(getattr(mesh, "name", "") or f"object{k}").replace("/", "_")
            rec.log(f"world/scene/{name}", _mesh3d(mesh), static=True)
        if self._geo is not None and self._truth_static:
            rec.log(
                "map/localization/truth", rr.GeoPoints(lat_lon=[self._geo.lat_lon(truth)], radii=[-7.0], colors=[_TRUTH_COLOR]), static=True
            )
        if terrain_mesh is not None:
            rec.log("world/terrain", _mesh3d(terrain_mesh, default_rgb=(90, 130, 60), alpha=terrain_alpha), static=True)
        elif terrain_vertices_ned_m is not None:
            if terrain_faces is None:
                raise ValueError("terrain_faces (M, 3) is required with terrain_vertices_ned_m")
            v = np.asarray(terrain_vertices_ned_m, dtype=float).reshape(-1, 3)
            f = np.asarray(terrain_faces, dtype=np.uint32).reshape(-1, 3)
            # Shade by height (altitude = -down) so that relief is readable from above.
            alt = -v[:, 2]
            span = float(np.ptp(alt)) or 1.0
            s = ((alt - alt.min()) / span)[:, None]
            colors = (np.array([70, 120, 50]) * (1 - s) + np.array([150, 130, 90]) * s).astype(np.uint8)
            rec.log("world/terrain", rr.Mesh3D(vertex_positions=v, triangle_indices=f, vertex_colors=colors), static=True)
        else:
            if terrain_extent_ne_m is None:
                terrain_extent_ne_m = (truth[0] - 150.0, truth[0] + 150.0, truth[1] - 150.0, truth[1] + 150.0)
            n0, n1, e0, e1 = (float(x) for x in terrain_extent_ne_m)
            d = self._ground_down_m
            quad = np.array([[n0, e0, d], [n1, e0, d], [n1, e1, d], [n0, e1, d]])
            rec.log(
                "world/terrain",
                rr.Mesh3D(vertex_positions=quad, triangle_indices=[[0, 1, 2], [0, 2, 3]], albedo_factor=(90, 130, 60, 255)),
                static=True,
            )

    # ------------------------------------------------------------------ vehicle

    def log_uav(self, t_s: float, pos_ned_m, R_ned_from_body, airspeed_mps: float, altitude_m: float, wind_ned_mps) -> None:
        """UAV pose (3,), (3, 3), and its airspeed, altitude and wind (3,) NED plots."""
        self._check_open()
        pos = np.asarray(pos_ned_m, dtype=float).reshape(3)
        R = np.asarray(R_ned_from_body, dtype=float).reshape(3, 3)
        self._point3("world/uav", t_s, pos, 0.3, _UAV_COLOR)
        self._row("world/uav/body", rr.Transform3D, t_s, translation=pos, mat3x3=R)
        last = self._last_path_point
        if last is None:
            self._last_path_point = (float(t_s), pos)
        elif float(t_s) - last[0] >= self.path_dt_s:
            if "world/uav/path" not in self._styled:
                self._style("world/uav/path", rr.LineStrips3D.from_fields(radii=[0.15], colors=[(80, 80, 80)]))
            self._row("world/uav/path", rr.LineStrips3D, t_s, strips=np.stack([last[1], pos]))
            self._last_path_point = (float(t_s), pos)
        if self._geo is not None:
            self._geo_point("map/uav", t_s, pos, 6.0, (40, 40, 220))
            lm = self._last_map_point_t
            if lm is None or float(t_s) - lm >= self.path_dt_s:
                self._geo_point("map/uav/track", t_s, pos, 2.0, (90, 90, 90))
                self._last_map_point_t = float(t_s)
        wind = np.asarray(wind_ned_mps, dtype=float).reshape(3)
        self._scalar("plots/airspeed_mps", t_s, airspeed_mps)
        self._scalar("plots/altitude_m", t_s, altitude_m)
        for k, name in enumerate(("north", "east", "down")):
            self._scalar(f"plots/wind/{name}", t_s, wind[k], color=_PALETTE[k])

    def log_target_motion(self, track_ned_m) -> None:
        """A moving target's true track over the whole flight, (N, 3) NED m, before the scene and the first
        timed row: the default 3D view frames it (with the orbit), and the truth is drawn where the target
        is at the time cursor (:meth:`log_target`), not where it started."""
        self._check_open()
        track = np.asarray(track_ned_m, dtype=float).reshape(-1, 3)
        track = track[np.all(np.isfinite(track), axis=1)]
        if len(track):
            self._target_track_ne = track[:, :2].copy()

    def log_target(self, t_s: float, truth_ned_m) -> None:
        """A moving target's true position (3,) NED now (``world/localization/truth`` with its pin) and its
        track (``world/target/track``, a segment every ``path_dt_s``). (Logged after a static truth, that
        is without :meth:`log_target_motion` first, it goes to ``world/target/now``: a static point would
        hide it.)"""
        self._check_open()
        p = np.asarray(truth_ned_m, dtype=float).reshape(3)
        now = "world/target/now" if self._truth_static else f"{LOCALIZATION}/truth"
        if now not in self._styled:
            self._style(now, _truth_points(None, "target now (truth)"))
            self._style(f"{now}/pin", rr.LineStrips3D.from_fields(radii=[0.25], colors=[_TRUTH_COLOR]))
        self._row(now, rr.Points3D, t_s, positions=p)
        self._row(f"{now}/pin", rr.LineStrips3D, t_s, strips=_pin_strip(p))
        last = self._last_target_point
        if last is None:
            self._last_target_point = (float(t_s), p)
        elif float(t_s) - last[0] >= self.path_dt_s:
            if "world/target/track" not in self._styled:
                self._style("world/target/track", rr.LineStrips3D.from_fields(radii=[0.3], colors=[_TRUTH_COLOR]))
            self._row("world/target/track", rr.LineStrips3D, t_s, strips=np.stack([last[1], p]))
            self._last_target_point = (float(t_s), p)
        if self._geo is not None:
            self._geo_point("map/target/now" if self._truth_static else "map/localization/truth", t_s, p, 7.0, _TRUTH_COLOR)

    def stores_image(self, ahead: int = 0) -> bool:
        """Would the image of the ``ahead``-th :meth:`log_camera` call from now (0: the next) be stored
        (every ``image_every_n``-th image)?"""
        return (self._images_seen + ahead) % self.image_every_n == 0

    def log_camera(
        self,
        t_s: float,
        pos_cam_ned_m,
        R_ned_from_cam_thesis,
        intrinsics,
        image_rgb: np.ndarray | None = None,
        detection_xy=None,
    ) -> None:
        """Camera pose (3,), (3, 3) thesis camera -> NED; intrinsics (fx, fy, ox, oy, w, h);
        optional (H, W, 3) uint8 image; detected pixel (2,) or None. With images, the detection is
        logged only alongside the images actually stored (every ``image_every_n``-th), so that
        the camera view never shows a detection over another frame's image."""
        self._check_open()
        rec = self._rec
        fx, fy, ox, oy, w, h = _intrinsics_tuple(intrinsics)
        if self._pinhole != (fx, fy, ox, oy, w, h):
            self._pinhole = (fx, fy, ox, oy, w, h)
            rec.log(
                "world/uav/camera",
                rr.Pinhole(
                    image_from_camera=[[fx, 0.0, ox], [0.0, fy, oy], [0.0, 0.0, 1.0]],
                    resolution=[w, h],
                    camera_xyz=rr.ViewCoordinates.RDF,
                    image_plane_distance=self.frustum_m,
                ),
                static=True,
            )
        R = np.asarray(R_ned_from_cam_thesis, dtype=float).reshape(3, 3) @ R_THESIS_CAM_FROM_RDF
        self._row("world/uav/camera", rr.Transform3D, t_s, translation=np.asarray(pos_cam_ned_m, dtype=float).reshape(3), mat3x3=R)
        image_logged = False
        if image_rgb is not None:
            if self._images_seen % self.image_every_n == 0:
                if self.jpeg_quality is None:
                    self._time(t_s)
                    rec.log("world/uav/camera", self._image(image_rgb))
                else:  # encoded on a worker thread (OpenCV releases the GIL), logged when done, in order
                    self._pending_images.append((float(t_s), self._encode_async(image_rgb)))
                    self._log_encoded(wait=False)
                image_logged = True
            self._images_seen += 1
        if image_rgb is not None and not image_logged:
            return  # the 2D view would show this detection over an older image
        if "world/uav/camera/detection" not in self._styled:
            self._style("world/uav/camera/detection", rr.Points2D.from_fields(radii=[4.0], colors=[(255, 255, 0)]))
        xy = np.zeros((0, 2)) if detection_xy is None else np.asarray(detection_xy, dtype=float).reshape(1, 2)
        self._row("world/uav/camera/detection", rr.Points2D, t_s, variable_length=True, positions=xy)

    def _encode_async(self, image_rgb: np.ndarray):
        """A Future of the JPEG ``rr.EncodedImage`` of ``image_rgb`` (converted to BGR here: the worker
        thread gets a private array, whatever the caller does with its buffer next)."""
        img = np.asarray(image_rgb)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"image_rgb must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
        bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        if self._encoder is None:
            from concurrent.futures import ThreadPoolExecutor

            self._encoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="uavloc-jpeg")
        quality = int(self.jpeg_quality)

        def encode():
            ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
            if not ok:
                raise RuntimeError("OpenCV failed to JPEG-encode the camera image")
            return rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg")

        return self._encoder.submit(encode)

    def _log_encoded(self, wait: bool) -> None:
        """Log the encoded images that are ready (all of them with ``wait``), oldest first, at their times."""
        pending = self._pending_images
        while pending and (wait or pending[0][1].done()):
            t_s, fut = pending.popleft()
            self._time(t_s)
            self._rec.log("world/uav/camera", fut.result())

    def _image(self, image_rgb: np.ndarray):
        img = np.asarray(image_rgb)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"image_rgb must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
        if self.jpeg_quality is None:
            return rr.Image(img, color_model="RGB")
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(self.jpeg_quality)])
        if not ok:
            raise RuntimeError("OpenCV failed to JPEG-encode the camera image")
        return rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg")

    def log_gimbal(self, t_s: float, commanded_rad, actual_rad) -> None:
        """Gimbal (azimuth, elevation) commanded and actual, radians (2,); plotted in degrees."""
        self._check_open()
        cmd = np.degrees(np.asarray(commanded_rad, dtype=float).reshape(2))
        act = np.degrees(np.asarray(actual_rad, dtype=float).reshape(2))
        self._scalar("plots/gimbal/az_cmd_deg", t_s, cmd[0], color=_PALETTE[0])
        self._scalar("plots/gimbal/az_deg", t_s, act[0], color=_PALETTE[1])
        self._scalar("plots/gimbal/el_cmd_deg", t_s, cmd[1], color=_PALETTE[2])
        self._scalar("plots/gimbal/el_deg", t_s, act[1], color=_PALETTE[3])

    # ------------------------------------------------------------------ estimates

    def log_estimates(
        self,
        t_s: float,
        raw_ned_m,
        lam_m: float | None,
        filters: Mapping[str, Any],
        errors_m: Mapping[str, float],
        *,
        used: bool = True,
        covariances: Mapping[str, Any] | None = None,
    ) -> None:
        """Raw estimate (3,) NED or None; lambda (m) or None; filters name -> (2,) NE (or (3,) NED)
        estimate or None; errors_m name -> horizontal error (m), key ``"raw"`` for the raw sample.
        ``used``: whether the raw sample entered the filters (else it is drawn under
        ``world/raw/rejected``). The raw point is drawn where it is given: the geolocation's own point,
        down included. ``covariances``: name -> (2, 2) or (3, 3) m^2 (or None), drawn as the 95 %
        horizontal ellipse around that estimate. None or non-finite values are skipped."""
        self._check_open()
        if raw_ned_m is not None:
            raw = np.asarray(raw_ned_m, dtype=float).reshape(3)
            if np.all(np.isfinite(raw)):
                if used:
                    self._point3(RAW_USED, t_s, raw, RAW_RADIUS_M, _RAW_COLOR)
                    self._geo_point("map/raw", t_s, raw, 2.0, _RAW_COLOR)
                else:
                    self._point3(RAW_REJECTED, t_s, raw, REJECTED_RADIUS_M, _REJECTED_COLOR)
        covariances = covariances or {}
        for name in filters:  # colours in the run's estimator order, estimates yet or not (as the plots)
            self._filter_color(name)
        for name, est in filters.items():
            if est is None:
                continue
            ne = np.asarray(est, dtype=float).reshape(-1)
            down = ne[2] if ne.size > 2 else self._ground_down_1(float(ne[0]), float(ne[1]))  # (n, e): on the ground there
            point = np.array([ne[0], ne[1], down])
            if not np.all(np.isfinite(point)):
                continue
            color = self._filter_color(name)
            self._point3(f"{LOCALIZATION}/estimators/{name}", t_s, point, ESTIMATE_RADIUS_M, color, label=name)
            self._geo_point(f"map/localization/estimators/{name}", t_s, point, 5.0, color)
            cov = covariances.get(name)
            P = None if cov is None else _drawable(cov)
            if P is not None:  # the ring is drawn when the rows are sent (ellipse_rings, all at once)
                entity = f"{LOCALIZATION}/estimators/{name}/ellipse95"
                if entity not in self._styled:
                    self._style(
                        entity, rr.LineStrips3D.from_fields(radii=[0.25], colors=[color], labels=[f"{name} 95 %"], show_labels=False)
                    )
                self._open_file()
                buf = self._buffers.get(entity)
                if buf is None:
                    buf = self._buffers[entity] = _EllipseBuffer()  # type: ignore[assignment]
                buf.add(t_s, point[:2].copy(), P, float(point[2]) - 0.2)  # type: ignore[attr-defined]
                if len(buf.times) >= self.batch_rows:
                    buf.send(self._rec, entity)
        for name, err in errors_m.items():
            if err is None or not math.isfinite(float(err)):
                continue
            color = _RAW_PLOT_COLOR if name == "raw" else self._filter_color(name)
            self._scalar(f"plots/error_m/{name}", t_s, err, color=color)
        if lam_m is not None and math.isfinite(float(lam_m)):
            self._scalar("plots/lambda_m", t_s, lam_m)

    def log_orbit(self, t_s: float, center_ne_m, radius_m: float, altitude_m: float, n_points: int = 73) -> None:
        """Orbit circle (centre (2,) NE, radius, altitude) at the flight altitude (``world/orbit``) and its
        projection on the ground (``world/orbit/ground``: on the scene's terrain after :meth:`log_scene`,
        else on the target's ground); logged only when it changed."""
        self._check_open()
        c = np.asarray(center_ne_m, dtype=float).reshape(2)
        key = (float(c[0]), float(c[1]), float(radius_m), float(altitude_m))
        if key == self._orbit:
            return
        self._orbit = key
        if not self._saved and self._view_orbit is None:
            self._view_orbit = ((key[0], key[1]), key[2], key[3])  # frames the default 3D view
        a = np.linspace(0.0, 2.0 * np.pi, n_points)
        strip = np.column_stack([c[0] + radius_m * np.cos(a), c[1] + radius_m * np.sin(a), np.full(n_points, -float(altitude_m))])
        if "world/orbit" not in self._styled:
            self._style("world/orbit", rr.LineStrips3D.from_fields(radii=[0.2], colors=[_ORBIT_COLOR]))
            self._style("world/orbit/ground", rr.LineStrips3D.from_fields(radii=[0.15], colors=[_ORBIT_GROUND_COLOR]))
        self._row("world/orbit", rr.LineStrips3D, t_s, strips=strip)
        ground = strip.copy()
        ground[:, 2] = self._ground_down_at(ground[:, 0], ground[:, 1]) - ORBIT_GROUND_LIFT_M
        self._row("world/orbit/ground", rr.LineStrips3D, t_s, strips=ground)

    def _ground_down_1(self, north_m: float, east_m: float) -> float:
        """:meth:`_ground_down_at` of one point, as a float (the terrain's float path when it has one)."""
        if self._terrain_height_at is not None:
            return -float(self._terrain_height_at(north_m, east_m))
        return float(self._ground_down_at(north_m, east_m))

    def _ground_down_at(self, north_m, east_m) -> np.ndarray:
        """The ground's down (m) under (north, east): the scene's terrain (:meth:`log_scene`), else the
        target's ground."""
        n = np.asarray(north_m, dtype=float)
        if self._terrain_height is None:
            return np.full(n.shape, self._ground_down_m)
        return -np.asarray(self._terrain_height(n, np.asarray(east_m, dtype=float)), dtype=float)

    def log_event(self, t_s: float, text: str, level: str = "INFO") -> None:
        """A text event (mode change) on the ``events`` log."""
        self._time(t_s)
        self._rec.log("events", rr.TextLog(str(text), level=level))


# ---------------------------------------------------------------------- reading back


def read_recording(path: str | Path, *, static: bool | None = None, by_archetype: bool = False) -> dict[str, int]:
    """Rows per entity path (without the leading '/') in the recording store of ``path``.

    ``static``: None counts all rows, True only static rows, False only rows
    on a timeline. ``by_archetype``: key ``"<entity>:<Archetype>"`` (e.g.
    ``"world/uav/camera:EncodedImage"``), counting the rows that carry that
    archetype. The recording-properties entity is left out.
    """
    import pyarrow.compute as pc
    from rerun.chunk import RrdReader

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no recording at {p}")
    counts: dict[str, int] = {}
    for chunk in RrdReader(p).stream():
        entity = chunk.entity_path.lstrip("/")
        if entity.startswith("__properties"):
            continue
        if static is not None and chunk.is_static != static:
            continue
        if not by_archetype:
            counts[entity] = counts.get(entity, 0) + chunk.num_rows
            continue
        batch = chunk.to_record_batch()
        present: dict[str, np.ndarray] = {}
        for name, column in zip(batch.schema.names, batch.columns):
            if ":" not in name:
                continue  # row ids and timelines
            arch = name.split(":", 1)[0]
            valid = pc.is_valid(column).to_numpy(zero_copy_only=False)
            present[arch] = present[arch] | valid if arch in present else valid
        for arch, rows in present.items():
            key = f"{entity}:{arch}"
            counts[key] = counts.get(key, 0) + int(rows.sum())
    return counts


def read_series(path: str | Path, entity_path: str):
    """A logged scalar series as a pandas DataFrame with columns ``t_s`` and ``value``, sorted by time."""
    import pandas as pd
    from rerun.chunk import RrdReader

    want = "/" + entity_path.lstrip("/")
    t_parts: list[np.ndarray] = []
    v_parts: list[np.ndarray] = []
    for chunk in RrdReader(Path(path)).stream():
        if chunk.entity_path != want or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        scol = next((n for n in names if n.endswith("Scalars:scalars")), None)
        if scol is None or TIMELINE not in names:
            continue
        t_ns = batch.column(TIMELINE).cast("int64").to_numpy(zero_copy_only=False)
        vals = batch.column(scol).to_pylist()
        t_parts.append(t_ns * 1e-9)
        v_parts.append(np.array([v[0] if v else np.nan for v in vals], dtype=float))
    if not t_parts:
        return pd.DataFrame({"t_s": np.zeros(0), "value": np.zeros(0)})
    df = pd.DataFrame({"t_s": np.concatenate(t_parts), "value": np.concatenate(v_parts)})
    return df.sort_values("t_s", kind="stable").reset_index(drop=True)


def read_blueprint(path: str | Path) -> dict[str, Any]:
    """The default blueprint stored in the recording ``path``, read back: ``views``, display name ->
    ``origin``, ``query`` (the contents' expressions, in order), ``legend_corner`` (rerun's Corner2D
    number, when set), ``time_ranges`` (the view's ``VisibleTimeRanges``, when set), ``eye_position`` and
    ``look_target`` (a 3D view's eye, when set); ``containers``: id -> kind and row/column shares;
    ``time_panel_state`` (rerun's PanelState number)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(Path(path))
    stores = reader.blueprints()
    if not stores:
        raise ValueError(f"{path}: holds no blueprint")
    by_id: dict[str, dict[str, Any]] = {}
    containers: dict[str, dict[str, Any]] = {}
    panel = None

    def last(batch, name):
        return batch.column(name).to_pylist()[-1] if name in batch.schema.names else None

    for chunk in reader.stream(store=stores[0]):
        ent, b = chunk.entity_path.strip("/"), chunk.to_record_batch()
        parts = ent.split("/")
        if parts[0] == "time_panel":
            panel = (last(b, "TimePanelBlueprint:state") or [None])[0]
        elif parts[0] == "container" and len(parts) == 2:
            c = containers.setdefault(parts[1], {})
            for key, col in (("kind", "container_kind"), ("rows", "row_shares"), ("cols", "col_shares")):
                v = last(b, f"ContainerBlueprint:{col}")
                if v is not None:
                    c[key] = v
        elif parts[0] == "view" and len(parts) >= 2:
            v = by_id.setdefault(parts[1], {})
            sub = parts[2:]
            if not sub:
                v["name"] = (last(b, "ViewBlueprint:display_name") or [None])[0]
                v["origin"] = (last(b, "ViewBlueprint:space_origin") or [None])[0]
            elif sub == ["ViewContents"]:
                v["query"] = last(b, "ViewContents:query")
            elif sub == ["PlotLegend"]:
                v["legend_corner"] = (last(b, "PlotLegend:corner") or [None])[0]
            elif sub == ["VisibleTimeRanges"]:
                v["time_ranges"] = last(b, "VisibleTimeRanges:ranges")
            elif sub == ["EyeControls3D"]:
                v["eye_position"] = np.asarray((last(b, "EyeControls3D:position") or [None])[0], float)
                v["look_target"] = np.asarray((last(b, "EyeControls3D:look_target") or [None])[0], float)
    views = {v.pop("name"): v for v in by_id.values() if v.get("name") is not None}
    return {"views": views, "containers": containers, "time_panel_state": panel}
