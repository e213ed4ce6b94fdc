"""Every value the schema accepts, the runtime accepts: components are built (and flown for a
moment) from values at each documented limit of every numeric scenario key.

For ``ge``/``le`` the limit itself is tried, for ``gt``/``lt`` a value just inside it. A value the
schema rejects because of another key (a cross-key rule) is skipped: the schema said no first,
which is the point. A value it accepts must build and fly a tick without error.
"""

from __future__ import annotations

import math
import typing

import pytest
from pydantic import BaseModel

from sim.config.errors import UavlocInputError
from sim.config.scenario import Scenario, load_scenario

SKIP = {"duration_s", "seed"}  # the run's length and seed: their limits are exercised everywhere else
SECTIONS_FLOWN = (
    "home",
    "aircraft",
    "initial",
    "mission",
    "camera",
    "gimbal",
    "telemetry",
    "tracker",
    "detector",
    "wind",
    "scene",
    "envelope",
    "localization",
)


def _numeric_limits(model: type[BaseModel], prefix: str = ""):
    for name, f in model.model_fields.items():
        key = f"{prefix}{name}"
        ann = f.annotation
        if typing.get_origin(ann) in (list, tuple, dict):
            continue  # list items (gusts, estimators) have no key path to override
        inner = [a for a in (ann, *typing.get_args(ann)) if isinstance(a, type) and issubclass(a, BaseModel)]
        if inner:
            yield from _numeric_limits(inner[0], key + ".")
            continue
        if key in SKIP or ann not in (int, float, typing.Optional[float], typing.Optional[int]):
            continue
        is_int = int in (ann, *typing.get_args(ann))
        for m in f.metadata:
            for kind in ("ge", "le", "gt", "lt"):
                v = getattr(m, kind, None)
                if v is None:
                    continue
                if kind in ("gt", "lt"):
                    step = 1 if is_int else max(1e-6, abs(v) * 1e-6)
                    v = v + step if kind == "gt" else v - step
                yield key, (int(v) if is_int else float(v))


def _default(key: str):
    node = Scenario()
    for part in key.split("."):
        node = getattr(node, part, None)  # an optional section (None by default) has no default below it
    return node


# a limit equal to the default is flown by every other test
LIMITS = sorted({(k, v) for k, v in _numeric_limits(Scenario) if k.split(".")[0] in SECTIONS_FLOWN and v != _default(k)})


def test_the_walk_finds_the_documented_limits():
    keys = {k for k, _ in LIMITS}
    assert {"initial.airspeed_mps", "mission.orbit.radius_m", "camera.rate_hz", "gimbal.rate_limit_dps"} <= keys
    assert len(LIMITS) > 40


@pytest.mark.parametrize("key,value", LIMITS, ids=[f"{k}={v:g}" for k, v in LIMITS])
def test_components_build_and_fly_at_each_limit(key, value):
    from sim.loop import simulate
    from sim.world import build

    # keys that need a companion to be valid at all (crosswind rejection needs a wind the station knows)
    companion = {"mission.reject_crosswind_deg": ["operator.wind_forecast={speed_mps: 2.24, from_deg: 270}"]}
    if key.startswith("scene.target.motion.") and key != "scene.target.motion.kind":  # a motion names its kind
        kind = "constant_velocity" if key.endswith(".heading_deg") else "random_walk"
        companion[key] = [f"scene.target.motion.kind={kind}"] + (
            ["scene.target.motion.speed_mps=1"] if not key.endswith(".speed_mps") else []
        )
    try:
        scn = load_scenario("thesis_orbit", [f"{key}={value!r}", "duration_s=0.2", *companion.get(key, [])])
    except UavlocInputError:
        pytest.skip("rejected by a cross-key rule of the schema")
    assert math.isfinite(value)
    res = simulate(build(scn, render=False))
    assert res.sim_time_s > 0 or res.termination != "duration"
