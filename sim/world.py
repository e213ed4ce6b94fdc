"""Builds the simulated world of a scenario: aircraft, autopilot, gimbal, scene and camera.

The loop (:mod:`sim.loop`) owns the clock; this module only wires parts
together from the scenario, so that each part keeps its own small interface.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from localization.geometry import (
    CameraIntrinsics,
    MountGeometry,
    R_body_from_vehicle,
    R_cam_from_ned,
    camera_center_ned,
)
from sim.config.scenario import Scenario


@dataclass
class World:
    scenario: Scenario
    fdm: Any
    autopilot: Any
    gimbal: Any
    scene: Any
    intrinsics: CameraIntrinsics
    mount: MountGeometry
    renderer: Any = None
    owns_renderer: bool = True

    @property
    def target_ned_m(self) -> np.ndarray:
        return np.asarray(self.scene.target.center_ned_m, float)

    @property
    def target_corners_ned_m(self) -> np.ndarray:
        return np.asarray(self.scene.target.corners_ned_m, float)

    def render(self, pos_ned_m, att_rad, gimbal_rad) -> np.ndarray:
        return self.renderer.render(pos_ned_m, att_rad, gimbal_rad)

    @staticmethod
    def R_ned_from_body(state) -> np.ndarray:
        e = state.euler_rad
        return R_body_from_vehicle(e[0], e[1], e[2])[0].T

    def R_ned_from_cam(self, state) -> np.ndarray:
        return R_cam_from_ned(state.euler_rad, self.gimbal.actual_rad)[0].T

    def camera_center(self, state) -> np.ndarray:
        return camera_center_ned(state.pos_ned_m, state.euler_rad, self.gimbal.actual_rad, self.mount)[0]

    def close(self) -> None:
        if self.renderer is not None and self.owns_renderer:
            self.renderer.close()
        close = getattr(self.fdm, "close", None)
        if close is not None:
            close()


def build_world(
    scn: Scenario,
    *,
    seed: int,
    rng_gimbal: np.random.Generator,
    render: bool,
    intrinsics: CameraIntrinsics,
    mount: MountGeometry,
    renderer=None,
    rng_image: Optional[np.random.Generator] = None,
) -> World:
    from sim.scene import load_scene
    from sim.sensors.gimbal import Gimbal, GimbalConfig
    from sim.vehicle.autopilot import Autopilot
    from sim.vehicle.fdm import ZagiFDM
    from sim.vehicle.wind import Gust, SteadyWind, Turbulence, WindConfig

    t = scn.scene.target
    scene = load_scene(
        scn.scene.file,
        overrides={"target": {"north_m": t.north_m, "east_m": t.east_m, "size_m": t.size_m, "yaw_deg": t.yaw_deg}},
    )
    w = scn.wind
    turb = Turbulence()
    if w.turbulence.type != "none":
        turb = Turbulence.preset(w.turbulence.severity, w.turbulence.type)
        if w.turbulence.windspeed_20ft_mps is not None:
            turb = Turbulence(turb.type, turb.severity, w.turbulence.windspeed_20ft_mps)
    wind = WindConfig(
        steady=SteadyWind(speed_mps=w.steady.speed_mps, from_deg=w.steady.from_deg),
        turbulence=turb,
        gusts=tuple(Gust(g.start_s, g.duration_s, tuple(g.amplitude_ned_mps)) for g in w.gusts),
    )
    i = scn.initial
    fdm = ZagiFDM(
        home_lat_deg=scn.home.lat_deg,
        home_lon_deg=scn.home.lon_deg,
        home_alt_m=scn.home.alt_m,
        pos_ne_m=(i.north_m, i.east_m),
        altitude_m=i.altitude_m,
        heading_deg=i.heading_deg,
        airspeed_mps=i.airspeed_mps,
        fdm_rate_hz=int(scn.aircraft.fdm_rate_hz),
        seed=seed,
        wind=wind,
    )
    autopilot = Autopilot(fdm.trim, rate_hz=int(scn.aircraft.autopilot_rate_hz), fdm_rate_hz=int(scn.aircraft.fdm_rate_hz))
    g = scn.gimbal
    bias = rng_gimbal.normal(0.0, g.bias_sigma_deg, 2)
    gimbal = Gimbal(
        GimbalConfig(
            rate_limit_dps=g.rate_limit_dps,
            time_constant_s=g.time_constant_s,
            az_limits_deg=g.az_limits_deg,
            el_limits_deg=g.el_limits_deg,
            bias_deg=(float(bias[0]), float(bias[1])),
            initial_deg=(scn.tracker.search_az_deg, scn.tracker.search_el_deg),
        )
    )
    owns = renderer is None
    if render and renderer is None:
        from sim.sensors.camera import CameraRenderer, ImageEffects

        e = scn.camera.effects
        seed_fx = int(rng_image.integers(0, 2**31 - 1)) if rng_image is not None else 0
        try:
            renderer = CameraRenderer(
                scene, intrinsics, mount,
                effects=ImageEffects(noise_sigma=e.noise_sigma, gain=e.gain, blur_sigma_px=e.blur_sigma_px, seed=seed_fx),
            )  # fmt: skip
        except Exception as exc:
            raise RuntimeError(
                f"could not start the offscreen EGL renderer ({type(exc).__name__}: {exc}). It needs Mesa's EGL: "
                "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 (`make system` does it as root), "
                "or fly without images: uavloc run ... --no-render"
            ) from exc
    return World(scn, fdm, autopilot, gimbal, scene, intrinsics, mount, renderer if render else None, owns)
