"""One conformance test per role (sim/roles.py): every implementation has every member its protocol
declares, hooks included, with a signature that accepts the protocol's calls; and the loop calls only
what the protocols declare (no getattr / hasattr / type probing)."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import typing
from pathlib import Path

import pytest

from sim import roles
from sim.config.scenario import load_scenario
from sim.world import build

ROOT = Path(__file__).resolve().parents[1]


def _members(proto: type) -> dict[str, object]:
    """The protocol's own members: name -> the declared object (a function, a property, or None for data)."""
    out: dict[str, object] = {}
    for klass in reversed(proto.__mro__):
        if klass in (object, typing.Protocol, typing.Generic):
            continue
        for name in getattr(klass, "__annotations__", {}):
            out.setdefault(name, None)
        for name, v in vars(klass).items():
            if not name.startswith("_") and (callable(v) or isinstance(v, property)):
                out[name] = v
    return out


def _call_shapes(fn) -> list[tuple[tuple, dict]]:
    """The argument shapes a caller of the protocol method may use: the required positionals, then with
    every optional one (positional ones by position, keyword-only by name)."""
    params = list(inspect.signature(fn).parameters.values())[1:]  # without self
    req = [p for p in params if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    opt = [p for p in params if p.default is not p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    kw = {p.name: None for p in params if p.kind == p.KEYWORD_ONLY}
    return [(tuple([None] * len(req)), {}), (tuple([None] * (len(req) + len(opt))), kw)]


def conformance_problems(obj, proto: type) -> list[str]:
    """What ``obj`` lacks of ``proto`` (empty: it conforms)."""
    out = []
    for name, decl in _members(proto).items():
        try:
            impl = getattr(obj, name)
        except AttributeError:
            out.append(f"lacks {name!r}")
            continue
        if decl is None or isinstance(decl, property):
            continue  # data (or a property): present is what a caller can rely on
        if not callable(impl):
            out.append(f"{name!r} is not callable")
            continue
        try:
            sig = inspect.signature(impl)
        except (TypeError, ValueError):
            continue  # a builtin without a signature: cannot be checked further
        for args, kwargs in _call_shapes(decl):
            try:
                sig.bind(*args, **kwargs)
            except TypeError as exc:
                out.append(f"{name}{sig} does not accept the protocol's call {name}{inspect.signature(decl)}: {exc}")
                break
    return out


def _implementations() -> dict[str, dict[str, object]]:
    """role -> {implementation name: object}, from components as world.build makes them."""
    from localization.estimators.base import builtin_kinds, make_estimator
    from sim.experiments.camera_honesty import _Probe
    from sim.output.base import NullRecorder
    from sim.output.output_worker import RemoteRecorder
    from sim.output.recording import Recorder
    from sim.vehicle.base import StaticVehicle

    found: dict[str, dict[str, object]] = {r: {} for r in roles.ROLES}
    built = []

    def take(c):
        built.append(c)
        for role in ("vehicle", "gimbal", "telemetry", "camera", "link", "station", "mission", "scoring", "recorder", "monitor", "faults"):
            obj = getattr(c, role)
            if obj is not None:
                found[role][type(obj).__name__] = obj
        found["detector"][type(c.station.detector).__name__] = c.station.detector
        found["estimator"].update(c.station.estimators)
        found["geolocator"][type(c.station.geolocator).__name__] = c.station.geolocator
        if c.station.registrar is not None:
            found["registrar"][type(c.station.registrar).__name__] = c.station.registrar

    short = ["duration_s=5"]
    take(build(load_scenario("thesis_orbit", short), render=False))
    take(build(load_scenario("thesis_orbit", [*short, "aircraft.autopilot=python", "telemetry.model=process"]), render=False))
    take(build(load_scenario("kestrel_2005", short), render=False))  # telemetry.model: sensors
    faults = [
        "faults.detection.drop_probability_per_frame=0.1",
        "faults.gps.outage_windows_s=[{start_s: 1, duration_s: 2}]",
        "faults.telemetry_link.lost_probability_per_record=0.1",
    ]
    take(build(load_scenario("thesis_orbit", [*short, *faults]), render=False))
    take(build(load_scenario("hilly", [*short, "localization.ground=terrain"]), render=False))
    take(build(load_scenario("moving_target_fast", short), render=False))  # cv_kalman, imm, triangulation
    rendered = build(load_scenario("thesis_orbit", short), render=True)
    take(rendered)
    take(build(load_scenario("kestrel_2005_map", short), render=True))  # the map registrar
    found["camera"]["_Probe"] = _Probe(rendered.camera, built[0].camera, rendered.station.detector)
    found["vehicle"]["StaticVehicle"] = StaticVehicle(built[0].vehicle.state)
    found["recorder"]["NullRecorder"] = NullRecorder()
    found["recorder"]["Recorder"] = Recorder.__new__(Recorder)  # the class's members (no file opened)
    found["recorder"]["RemoteRecorder"] = RemoteRecorder.__new__(RemoteRecorder)
    for k in builtin_kinds():
        try:
            found["estimator"][f"kind {k}"] = make_estimator(k)
        except ValueError:
            pass  # needs parameters: the scenarios' instances above stand for it
    for c in built:
        c.close()
    return found


@pytest.fixture(scope="module")
def implementations():
    return _implementations()


EXPECTED = {  # every implementation the module docstring of sim/roles.py names
    "vehicle": {"XmlAutopilotedAircraft", "AutopilotedAircraft", "StaticVehicle"},
    "gimbal": {"Gimbal"},
    "telemetry": {"TelemetryModel", "ProcessTelemetry", "SensorTelemetry", "GpsOutageTelemetry"},
    "camera": {"AnalyticCamera", "RenderedCamera", "_Probe"},
    "link": {"VideoLink", "FaultyLink"},
    "detector": {"PassThroughDetector", "ColourDetector", "FaultyDetector"},
    "geolocator": {"FlatGeolocator", "TerrainGeolocator"},
    "station": {"GroundStation"},
    "mission": {"Mission"},
    "scoring": {"Scoring"},
    "recorder": {"NullRecorder", "Recorder", "RemoteRecorder"},
    "monitor": {"EnvelopeMonitor"},
    "faults": {"FaultSet"},
    "registrar": {"MapRegistrar"},
}


@pytest.mark.parametrize("role", sorted(roles.ROLES))
def test_every_implementation_conforms_to_its_role(implementations, role):
    impls = implementations[role]
    assert EXPECTED.get(role, set()) <= set(impls), f"{role}: not built: {EXPECTED[role] - set(impls)}"
    proto = roles.ROLES[role]
    for name, obj in impls.items():
        assert conformance_problems(obj, proto) == [], f"{role}: {name}"
        if role not in ("recorder",):  # (the recorders above are bare instances: their data is set in __init__)
            assert isinstance(obj, proto), f"{role}: {name}"


def test_the_checker_finds_a_missing_hook_and_a_wrong_signature():
    class NoHook:
        kind, defers_readback, dropped = "x", False, {}

        def capture(self, t_s, state, gimbal_actual_rad): ...
        def resolve(self, frame): ...
        def start_run(self, stores_image): ...  # one argument short
        def close(self): ...

    probs = conformance_problems(NoHook(), roles.Camera)
    assert any("drain_events" in p for p in probs) and any("start_run" in p for p in probs), probs


def test_components_are_typed_by_role():
    from sim.world import Components

    hints = {f.name: f.type for f in dataclasses.fields(Components)}
    for role in ("vehicle", "gimbal", "camera", "telemetry", "link", "station", "mission", "recorder", "scoring"):
        assert hints[role].startswith("roles."), (role, hints[role])


def _probing_calls(fn: ast.AST) -> list[str]:
    """getattr / hasattr / type() calls in ``fn`` (``type(x).__name__``, a message's text, is no probe)."""
    named = {id(n.value) for n in ast.walk(fn) if isinstance(n, ast.Attribute) and n.attr == "__name__"}
    bad = []
    for node in ast.walk(fn):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("getattr", "hasattr"):
            bad.append(f"{node.func.id} at line {node.lineno}")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "type" and id(node) not in named:
            bad.append(f"type() at line {node.lineno}")
    return bad


def test_the_loop_calls_only_what_the_protocols_declare():
    tree = ast.parse((ROOT / "sim" / "loop.py").read_text())
    funcs = {n.name: n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    for name in ("simulate", "_start_recording"):
        assert _probing_calls(funcs[name]) == [], name
    probe = ast.parse("def f(c):\n    x = getattr(c, 'kind', None)\n    return type(c) is int\n").body[0]
    assert len(_probing_calls(probe)) == 2  # the reader does see a probe
