"""The rendered camera: pyrender's offscreen image of the scene from the true pose (EGL, CPU)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from localization.geometry import (
    CameraIntrinsics,
    MountGeometry,
    R_cam_from_ned,
    camera_center_ned,
)
from sim.sensors.base import Frame

EGL_HELP = (
    "It needs Mesa's EGL: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 "
    "(`make system` does it as root), or fly without images: uavloc run ... --no-render"
)


@dataclass(frozen=True)
class ImageEffectsConfig:
    """The scenario's ``camera.effects`` (made by :func:`sim.world.build`; defaults: the section's, all
    off): ``gain``, then a Gaussian blur of ``blur_sigma_px``, then additive Gaussian noise of 1 sigma
    ``noise_sigma`` (0-255 scale); the noise's seed is drawn when the camera starts."""

    gain: float = 1.0
    blur_sigma_px: float = 0.0
    noise_sigma: float = 0.0

    @property
    def active(self) -> bool:
        return self.gain != 1.0 or self.blur_sigma_px > 0 or self.noise_sigma > 0


class _PendingImage:
    """A frame's image still being rasterised (:attr:`RenderedCamera.deferred_readback`); ``redo``:
    the pose of a partial frame, drawn whole after all if the recording turns out to store it."""

    __slots__ = ("camera", "ticket", "redo")

    def __init__(self, camera: "RenderedCamera", ticket: int, redo=None):
        self.camera, self.ticket, self.redo = camera, ticket, redo

    def get(self) -> tuple[np.ndarray, tuple | None, tuple | None]:
        """(image, the rectangle outside which it is black or None, the rectangle outside which no pixel
        passes the detector's colour threshold or None)."""
        cam = self.camera
        r = cam.renderer
        region = r.black_outside(self.ticket) if self.redo is not None else None
        within = getattr(r, "mask_within", None)
        within = within(self.ticket) if within is not None else None
        img = r.result(self.ticket)
        # drawn partial (region: not with image effects, whose noise a redraw would shift) but predicted
        # wrongly: the recording stores this image, so it is drawn whole (the same pose: the same bound)
        if region is not None and cam.keep_whole(0):
            img, region, within = cam.redraw(*self.redo), None, region
        if self.camera.distortion_maps is not None:
            from localization.distortion import distort_image

            img, region, within = distort_image(img, self.camera.distortion_maps), None, None
        return img, region, within


class RenderedCamera:
    """Frames carry the (H, W, 3) uint8 image; the detector finds the target in it.

    ``deferred_readback`` (off unless the loop switches it on): :meth:`capture` only starts the
    rendering and the frame carries a placeholder until :meth:`resolve` (the loop calls it when
    the frame arrives at the ground station, after the video link's latency), so that Mesa's
    rasteriser threads work while the loop flies on. The images are the same; frames are
    finished in capture order.
    """

    kind = "rendered"  # metrics.json "camera": how the run saw
    deferred_readback = False
    dropped: dict = {}  # (no honesty checks of its own: it draws what is there)
    # Partial frames (build() switches them on: camera.partial_frames, a colour detector, no lens or
    # image effects; CameraRenderer.enable_partial): a frame whose image the recording will not store
    # is drawn only where the detector can find its colours, black elsewhere; the detections are
    # those of the whole frame. ``keep_whole(ahead)`` (the loop sets it from the recorder) says
    # whether the recording stores the image of the frame ``ahead`` frames after the next to arrive,
    # ``frames_ahead()`` how many frames are in flight; a frame predicted wrongly is drawn whole.
    partial_frames = False
    keep_whole = staticmethod(lambda ahead: True)
    frames_ahead = staticmethod(lambda: 0)

    def __init__(
        self, renderer, mount: MountGeometry, owns_renderer: bool = True, *, misalignment_rad=None, distortion_maps=None, motion=None
    ):
        self.renderer = renderer
        self.mount = mount
        self.owns_renderer = owns_renderer
        # the camera's errors (sim.sensors.camera_errors): the mount misalignment turns the true pose;
        # the lens remaps each rendered (pinhole) image with maps built once (localization.distortion)
        self.misalignment_rad = None if misalignment_rad is None else np.asarray(misalignment_rad, float)
        self.distortion_maps = distortion_maps
        self.motion = motion  # sim.scene.motion.TargetMotion of a moving target, or None
        if motion is None and getattr(renderer, "target_offset_ned_m", None) is not None:
            renderer.set_target_offset(None)  # a reused renderer: the cloth back where the scene put it

    @classmethod
    def start(
        cls,
        scene,
        intrinsics: CameraIntrinsics,
        mount: MountGeometry,
        effects: ImageEffectsConfig,
        rng: np.random.Generator,
        motion=None,
        engine: str = "auto",
    ) -> "RenderedCamera":
        """Start the EGL renderer for ``scene`` with the image ``effects`` (their noise seeded from ``rng``);
        ``engine``: the scenario's ``camera.engine`` (:class:`sim.sensors.camera.CameraRenderer`)."""
        from sim.sensors.camera import CameraRenderer, ImageEffects

        e = effects
        seed_fx = int(rng.integers(0, 2**31 - 1))
        try:
            renderer = CameraRenderer(
                scene, intrinsics, mount,
                effects=ImageEffects(noise_sigma=e.noise_sigma, gain=e.gain, blur_sigma_px=e.blur_sigma_px, seed=seed_fx),
                engine=engine,
            )  # aligned by hand # fmt: skip
        except Exception as exc:
            raise RuntimeError(f"could not start the offscreen EGL renderer ({type(exc).__name__}: {exc}). {EGL_HELP}") from exc
        return cls(renderer, mount, motion=motion)

    def capture(self, t_s: float, state, gimbal_actual_rad) -> Frame:
        att = state.euler_rad
        if self.misalignment_rad is not None:
            from sim.sensors.camera_errors import misaligned_attitude

            att = misaligned_attitude(att, self.misalignment_rad)
        centre = camera_center_ned(state.pos_ned_m, att, gimbal_actual_rad, self.mount)[0]
        R = R_cam_from_ned(att, gimbal_actual_rad)[0].T
        if self.motion is not None:  # the cloth where it is at the capture time (draped there)
            self.renderer.set_target_offset(self.motion.translation_ned_m(t_s))
        if self.deferred_readback and hasattr(self.renderer, "submit"):
            pos = state.pos_ned_m
            if self.partial_frames and not self.keep_whole(self.frames_ahead()):
                offset = self.renderer.target_offset_ned_m  # the cloth where it was at capture (moving targets)
                img = _PendingImage(
                    self,
                    self.renderer.submit(pos, att, gimbal_actual_rad, whole=False),
                    (pos, att, np.array(gimbal_actual_rad, float), offset),
                )
            else:
                img = _PendingImage(self, self.renderer.submit(pos, att, gimbal_actual_rad))
        else:
            img = self.renderer.render(state.pos_ned_m, att, gimbal_actual_rad)
            if self.distortion_maps is not None:
                from localization.distortion import distort_image

                img = distort_image(img, self.distortion_maps)
        return Frame(t_s, img, None, centre, R, np.array(state.pos_ned_m, float), np.array(state.euler_rad, float))

    def redraw(self, pos_ned_m, att_rad, gimbal_rad, target_offset_ned_m) -> np.ndarray:
        """The whole frame of a capture, drawn now: with the cloth where it was then (later captures of a
        moving target have moved it since), and put back afterwards."""
        r = self.renderer
        now = r.target_offset_ned_m
        r.set_target_offset(target_offset_ned_m)
        try:
            return r.render(pos_ned_m, att_rad, gimbal_rad)
        finally:
            r.set_target_offset(now)

    @property
    def defers_readback(self) -> bool:
        return self.deferred_readback

    def start_run(self, stores_image, frames_ahead) -> None:
        """The loop is about to fly: read each image back when its frame arrives (not at capture), and
        with partial frames draw whole only the images the recording stores (``stores_image(ahead)``;
        ``frames_ahead()``: how many frames are in flight)."""
        self.deferred_readback = True
        if self.partial_frames:
            self.keep_whole, self.frames_ahead = stores_image, frames_ahead

    def drain_events(self) -> list[tuple[float, str]]:
        return []  # occlusion is simply drawn

    @staticmethod
    def resolve(frame: Frame) -> Frame:
        """``frame`` with its image read back (a frame of :attr:`deferred_readback`), else itself."""
        if isinstance(frame.image, _PendingImage):
            img, region, within = frame.image.get()
            return dataclasses.replace(frame, image=img, image_black_outside=region, image_mask_within=within)
        return frame

    def close(self) -> None:
        if self.owns_renderer:
            self.renderer.close()
