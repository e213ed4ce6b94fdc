"""The one config boundary, checked on built components (#20): no scenario schema object
(a ``pydantic.BaseModel``) is reachable from what :func:`sim.world.build` returns, except through
``Components.scenario`` (what the run flew, for the outputs) and the scene (the scene FILE's own
schema, sim/scene/config.py, is allowed); and no schema-free module (tests/test_layout.py's rule)
reads an attribute of one while the components are built and flown.

tests/test_layout.py says that no component module imports the schema; this says that none is
handed one either (duck-typed, without the import), to keep or to read once."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import sys
import types
from collections.abc import Iterator

import numpy as np
import pytest
from pydantic import BaseModel

from sim.config.scenario import load_scenario
from sim.loop import simulate
from sim.world import Components, build
from test_layout import _schema_free

ALLOWED_SCHEMA_MODULES = ("sim.scene.config",)  # the scene file's schema (held by the scene)
SKIPPED_FIELDS = ("scenario", "scene")  # Components fields not walked (see the module docstring)
LEAVES = (str, bytes, bytearray, int, float, complex, bool, type(None), range, np.ndarray, np.generic, np.dtype)
OPAQUE = (types.ModuleType, type, types.BuiltinFunctionType, types.CodeType, np.random.Generator, np.random.BitGenerator)
OPAQUE_PACKAGES = ("jsbsim", "_jsbsim")  # the JSBSim FDM handle and its property nodes (C++: nothing Python inside)


def _children(obj) -> Iterator[tuple[str, object]]:
    """(name, value) of everything ``obj`` holds: its attributes (``__dict__``, ``__slots__``),
    dataclass fields, container items, a bound method's object, a function's closure, a partial's parts."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield f"[{k!r}]#key", k
            yield f"[{k!r}]", v
        return
    if isinstance(obj, (list, tuple, set, frozenset)) or type(obj).__name__ == "deque":
        for i, v in enumerate(obj):
            yield f"[{i}]", v
        return
    if isinstance(obj, types.MethodType):
        yield ".__self__", obj.__self__
        yield ".__func__", obj.__func__
        return
    if isinstance(obj, types.FunctionType):
        for name, cell in zip(obj.__code__.co_freevars, obj.__closure__ or ()):
            try:
                yield f".<closure {name}>", cell.cell_contents
            except ValueError:  # an empty cell
                pass
        for i, d in enumerate(obj.__defaults__ or ()):
            yield f".<default {i}>", d
        for k, d in (obj.__kwdefaults__ or {}).items():
            yield f".<default {k}>", d
        return
    if isinstance(obj, functools.partial):
        yield ".func", obj.func
        yield ".args", obj.args
        yield ".keywords", obj.keywords
        return
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            yield f".{f.name}", getattr(obj, f.name, None)
    d = getattr(obj, "__dict__", None)
    if isinstance(d, dict):
        for k, v in d.items():
            yield f".{k}", v
    for cls in type(obj).__mro__:
        for s in getattr(cls, "__slots__", ()):
            if s not in ("__dict__", "__weakref__") and hasattr(obj, s):
                yield f".{s}", getattr(obj, s)


def schema_objects(roots: dict[str, object], skip=()) -> list[tuple[str, str]]:
    """(path, class) of every schema object (a ``BaseModel`` not of ALLOWED_SCHEMA_MODULES) reachable
    from ``roots`` (name -> object), each found once; objects in ``skip`` (and what only they reach)
    are not walked."""
    seen = {id(s) for s in skip}
    found = []
    stack = [(name, obj) for name, obj in roots.items()]
    while stack:
        path, obj = stack.pop()
        if id(obj) in seen or isinstance(obj, LEAVES) or isinstance(obj, OPAQUE):
            continue
        seen.add(id(obj))
        if type(obj).__module__.split(".")[0] in OPAQUE_PACKAGES:
            continue
        if isinstance(obj, BaseModel):
            if not type(obj).__module__.startswith(ALLOWED_SCHEMA_MODULES):
                found.append((path, f"{type(obj).__module__}.{type(obj).__qualname__}"))
            continue
        stack.extend((path + name, v) for name, v in _children(obj))
    return sorted(found)


def component_schema_objects(c: Components) -> list[tuple[str, str]]:
    roots = {f.name: getattr(c, f.name) for f in dataclasses.fields(c) if f.name not in SKIPPED_FIELDS}
    return schema_objects(roots, skip=(c.scene, c.scenario))


@contextlib.contextmanager
def schema_reads():
    """Yields the list of ``(module:line, Class.attribute)`` of every attribute of a schema object (not of
    ALLOWED_SCHEMA_MODULES) that code of a schema-free module (or of ``localization``, which imports no
    ``sim`` at all) reads while the block runs."""
    reads: list[tuple[str, str]] = []

    def spy(self, name):
        caller = sys._getframe(1)
        mod = caller.f_globals.get("__name__", "")
        if (_schema_free(mod) or mod.startswith("localization")) and not type(self).__module__.startswith(ALLOWED_SCHEMA_MODULES):
            reads.append((f"{mod}:{caller.f_lineno}", f"{type(self).__name__}.{name}"))
        return object.__getattribute__(self, name)

    assert "__getattribute__" not in vars(BaseModel)
    BaseModel.__getattribute__ = spy
    try:
        yield reads
    finally:
        del BaseModel.__getattribute__


CAMERA_ERRORS = [
    "camera.distortion.lens_k1_k2_p1_p2_k3=[-0.2,0.05,0.001,-0.001,0.0]",
    "camera.calibration_error.fx_px=6",
    "gimbal.mount_misalignment_deg=[0.5,-1.0,0.3]",
    "telemetry.clock.offset_s=0.05",
    "telemetry.clock.jitter_sigma_s=0.01",
    "telemetry.latency_s=0.2",
]
FAULTS = [
    "faults.detection.drop_probability_per_frame=0.1",
    "faults.detection.false_blob_probability_per_frame=0.05",
    "faults.gps.outage_windows_s=[{start_s: 5, duration_s: 4}]",
    "faults.telemetry_link.lost_probability_per_record=0.1",
    "faults.video_link.frame_drop_probability_per_frame=0.1",
    "faults.gimbal.limit_windows_s=[{start_s: 8, duration_s: 3}]",
]
CASES = {
    "thesis_orbit": ("thesis_orbit", [], False),
    "thesis_orbit_errors_faults_wind_estimate": (
        "thesis_orbit",
        CAMERA_ERRORS + FAULTS + ["localization.wind=estimate", "wind.gusts=[{start_s: 3, duration_s: 2, amplitude_ned_mps: [0, 1, 0]}]"],
        False,
    ),
    "turbulence_process_faults": ("turbulence", FAULTS + ["telemetry.model=process"], False),
    "crosswind_sensors_faults_python_autopilot": ("crosswind", FAULTS + ["telemetry.model=sensors", "aircraft.autopilot=python"], False),
    "hilly_terrain_map": ("hilly", ["localization.ground=terrain", "localization.map.height_sigma_m=1.0"], False),
    "moving_target": ("moving_target", [], False),
    "kestrel_2005": ("kestrel_2005", [], False),  # (its camera, mount and clock errors all on)
    "search_and_orbit": ("search_and_orbit", [], False),
    "thesis_orbit_rendered_errors_faults": ("thesis_orbit", CAMERA_ERRORS + FAULTS + ["camera.effects.noise_sigma=2"], True),
    "hilly_rendered_terrain": ("hilly", ["localization.ground=terrain"], True),
}


@pytest.mark.parametrize(
    "case",
    [pytest.param(k, marks=pytest.mark.render) if v[2] else k for k, v in CASES.items()],
)
def test_no_schema_object_reaches_or_is_read_by_the_components(case):
    name, overrides, render = CASES[case]
    scn = load_scenario(name, ["duration_s=10", *overrides])
    with schema_reads() as reads:
        c = build(scn, render=render)
        try:
            found = component_schema_objects(c)
        except BaseException:
            c.close()
            raise
        simulate(c)  # (closes the components)
    problems = [f"reachable: {path}: {cls}" for path, cls in found]
    problems += [f"read: {where} reads {what}" for where, what in sorted(set(reads))]
    assert not problems, "\n".join(problems)


def test_the_walker_finds_a_schema_object_hidden_two_levels_deep():
    from sim.config.camera_error_spec import ClockSpec
    from sim.config.scenario import DetectorSpec

    class Slotted:
        __slots__ = ("inner",)

        def __init__(self, inner):
            self.inner = inner

    @dataclasses.dataclass(frozen=True)
    class Holder:
        parts: tuple

    spec = ClockSpec(offset_s=0.1)
    deep = types.SimpleNamespace(a=types.SimpleNamespace(b=spec))
    assert schema_objects({"x": deep}) == [("x.a.b", "sim.config.camera_error_spec.ClockSpec")]
    hidden = Holder((Slotted({"k": [spec]}),))
    assert schema_objects({"x": hidden}) == [("x.parts[0].inner['k'][0]", "sim.config.camera_error_spec.ClockSpec")]
    det = DetectorSpec()
    closure = (lambda: det.min_area_px) if det else None
    assert schema_objects({"f": types.SimpleNamespace(cb=closure)}) == [("f.cb.<closure det>", "sim.config.scenario.DetectorSpec")]
    cyclic = types.SimpleNamespace()
    cyclic.me, cyclic.spec = cyclic, spec
    assert schema_objects({"c": cyclic}) == [("c.spec", "sim.config.camera_error_spec.ClockSpec")]
    assert schema_objects({"x": deep}, skip=(deep.a,)) == []  # what only a skipped object reaches is not walked
    assert schema_objects({"x": np.zeros(3), "y": (1, "a", None)}) == []


def test_the_read_spy_sees_a_component_module_read_a_schema_object():
    from sim.config.camera_error_spec import ClockSpec
    from sim.sensors.camera_errors import ClockConfig
    from sim.world import frozen_config

    spec = ClockSpec(offset_s=0.1)
    ns: dict = {"__name__": "sim.sensors.some_component", "spec": spec}
    with schema_reads() as reads:
        exec(compile("value = spec.offset_s\nmissing = getattr(spec, 'nope', None)", "<component>", "exec"), ns)
        frozen_config(ClockConfig, spec)  # sim.world reads it: the boundary
    assert "__getattribute__" not in vars(BaseModel) and ns["value"] == 0.1
    assert reads == [("sim.sensors.some_component:1", "ClockSpec.offset_s"), ("sim.sensors.some_component:2", "ClockSpec.nope")]


def test_the_scene_files_own_schema_is_allowed():
    from sim.scene.config import SunConfig

    assert schema_objects({"x": [SunConfig()]}) == []
