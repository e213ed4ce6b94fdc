"""``scene.target.motion``: how the target moves (the schema; :mod:`sim.scene.motion` runs it)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from sim.config.limits import MAX_TARGET_SPEED_MPS
from sim.config.schema_base import Strict


class TargetMotionSpec(Strict):
    """The target's motion. ``stationary`` (default): where ``scene.target`` puts it, as always.
    ``constant_velocity``: from there at ``speed_mps`` towards ``heading_deg``. ``waypoints``: from
    there through ``waypoints_ne_m`` at ``speed_mps``, then back to the start and round again
    (``at_end: loop``) or stopped at the last point (``stop``). ``random_walk``: a velocity random
    walk (white acceleration, ``accel_sigma_mps2`` per axis, in steps of ``step_s``) from rest, the
    speed capped at ``speed_mps``, turned back towards the start beyond ``radius_m``; drawn from the
    scenario seed's target stream (``sim.world``: child 9). The target stays on the terrain."""

    kind: Literal["stationary", "constant_velocity", "waypoints", "random_walk"] = "stationary"
    speed_mps: float = Field(
        0.0,
        ge=0,
        le=MAX_TARGET_SPEED_MPS,
        description="constant_velocity, waypoints: the ground speed; random_walk: the speed cap",
    )
    heading_deg: float = Field(0.0, ge=-360, le=360, description="constant_velocity: course, clockwise from north")
    waypoints_ne_m: list[tuple[float, float]] = Field(
        [], description="waypoints: north/east points visited in order after the start (scene.target north/east)"
    )
    at_end: Literal["loop", "stop"] = Field(
        "loop", description="waypoints: loop: back to the start and round again; stop: stay at the last point"
    )
    accel_sigma_mps2: float = Field(0.3, ge=0, le=10, description="random_walk: 1 sigma of the acceleration per axis")
    # at least 0.01 s: a walk of 1e-7 s steps would draw ~1e9 of them for a 240 s run (a hang, not a target)
    step_s: float = Field(
        0.1, ge=0.01, le=10, description="random_walk: time step of the walk (positions in between are linear), 0.01-10 s"
    )
    radius_m: float = Field(200.0, gt=0, le=5000, description="random_walk: beyond this distance from the start the target turns back")

    @model_validator(mode="before")
    @classmethod
    def _kind_given(cls, data):
        # a motion with a speed, a heading or waypoints but no kind would silently be a stationary target
        if isinstance(data, dict) and "kind" not in data and set(data) - {"kind"}:
            raise ValueError(
                f"give the motion's kind (stationary, constant_velocity, waypoints or random_walk) with its {', '.join(sorted(data))}"
            )
        return data

    @model_validator(mode="after")
    def _needs(self):
        if self.kind == "waypoints":
            if not self.waypoints_ne_m:
                raise ValueError("kind waypoints needs `waypoints_ne_m: [[north, east], ...]`")
            if not self.speed_mps > 0:
                raise ValueError(f"kind waypoints needs speed_mps > 0 (at most {MAX_TARGET_SPEED_MPS} m/s)")
        if self.kind == "random_walk" and not self.speed_mps > 0:
            raise ValueError(f"kind random_walk needs speed_mps > 0, its speed cap (at most {MAX_TARGET_SPEED_MPS} m/s)")
        return self
