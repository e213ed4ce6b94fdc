"""Where a --no-render closed-loop run spends its time: us per FDM step, by component.

Flies thesis_orbit (240 s, --no-render, no recorder) twice: once plain, for the
real-time factor, and once with the loop's components wrapped in timers (only
outermost calls are timed, so nothing is counted twice). Each row is the
component's wall time divided by the number of FDM steps, so the rows add up
to the loop's cost per step; "loop body (rest)" is what is left: the loop's own
Python (modulo tests, queue, attribute reads, the state fields the loop reads
itself) plus the timers' overhead.

The FDM state is built lazily (sim.vehicle.fdm): a field's cost is paid by
the first component that reads it at that step (guidance, autopilot,
telemetry, camera), not inside ZagiFDM.step.
"""

from __future__ import annotations

import time
from contextlib import contextmanager

SCENARIO = "thesis_orbit"
DURATION_S = 240.0

# (label, module, attribute path) of what is timed; the loop calls these at the rates shown
PARTS = (
    ("ZagiFDM.step (JSBSim + state)", "sim.vehicle.fdm", "ZagiFDM.step"),
    ("gimbal servo (advance_steps, lazily)", "sim.sensors.gimbal", "Gimbal.advance_steps"),
    ("mission guidance (50 Hz)", "sim.ground.mission", "Mission.guidance_command"),
    ("Autopilot.compute (50 Hz)", "sim.vehicle.autopilot", "Autopilot.compute"),
    ("mission bookkeeping (50 Hz)", "sim.ground.mission", "Mission.orbit_radius_error"),
    ("mission events (50 Hz)", "sim.ground.mission", "Mission.poll_events"),
    ("envelope monitor (10 Hz)", "sim.vehicle.envelope", "EnvelopeMonitor.check"),
    ("telemetry sample (10 Hz)", "sim.sensors.telemetry", "TelemetryModel.sample"),
    ("analytic camera capture (5 Hz)", "sim.sensors.analytic_camera", "AnalyticCamera.capture"),
    ("ground station frame (5 Hz)", "sim.ground.station", "GroundStation.process"),
    ("loop stopwatch (2-4 per step)", "sim.ground.station", "Stopwatch.add"),
)


class _Timers:
    def __init__(self) -> None:
        self.total: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.depth = 0

    def wrap(self, label: str, fn):
        total, calls, pc = self.total, self.calls, time.perf_counter
        total[label], calls[label] = 0.0, 0

        def timed(*args, **kwargs):
            if self.depth:
                return fn(*args, **kwargs)
            self.depth = 1
            t0 = pc()
            try:
                return fn(*args, **kwargs)
            finally:
                total[label] += pc() - t0
                calls[label] += 1
                self.depth = 0

        return timed


@contextmanager
def _instrumented(timers: _Timers):
    import importlib

    undo = []
    for label, mod_name, path in PARTS:
        mod = importlib.import_module(mod_name)
        owner_name, _, attr = path.rpartition(".")
        owner = getattr(mod, owner_name) if owner_name else mod
        orig = owner.__dict__[attr] if owner_name else getattr(mod, attr)
        if isinstance(orig, staticmethod):
            setattr(owner, attr, staticmethod(timers.wrap(label, orig.__func__)))
        else:
            setattr(owner, attr, timers.wrap(label, orig))
        undo.append((owner, attr, orig))
    try:
        yield
    finally:
        for owner, attr, orig in reversed(undo):
            setattr(owner, attr, orig)


def _fly(timers: _Timers | None):
    """Build the components (start-up: scene, JSBSim load and trim) and time :func:`simulate` alone."""
    from sim.config.scenario import load_scenario
    from sim.loop import simulate
    from sim.world import build

    scn = load_scenario(SCENARIO, [f"duration_s={DURATION_S}"])
    t0, c0 = time.perf_counter(), time.process_time()
    components = build(scn, render=False)
    setup_s = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    if timers is None:
        res = simulate(components)
    else:
        with _instrumented(timers):
            res = simulate(components)
    loop_wall, loop_cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = int(round(res.sim_time_s * scn.aircraft.fdm_rate_hz))
    if timers is None:
        timers_cpu["loop"] = loop_cpu
    return res, setup_s + loop_wall, setup_s, steps


timers_cpu: dict[str, float] = {}


def jsbsim_alone_us(seconds: float = 60.0) -> float:
    """us per JSBSim run() on the trimmed Zagi in calm air (no Python around it)."""
    from sim.vehicle.fdm import ZagiFDM

    fdm = ZagiFDM(40.2338, -111.6585, 1387.0, altitude_m=60.0)
    run = fdm._fdm.run
    n = int(seconds * fdm.rate_hz)
    t0 = time.perf_counter()
    for _ in range(n):
        run()
    return (time.perf_counter() - t0) / n * 1e6


def run() -> list[tuple[str, float, str]]:
    rows: list[tuple[str, float, str]] = []
    res, wall, setup_s, steps = _fly(None)
    loop_s = wall - setup_s
    rows.append(("loop real-time factor (plain run, start-up excluded)", res.sim_time_s / loop_s, "sim s / wall s"))
    rows.append(("loop per FDM step (plain run)", loop_s / steps * 1e6, "us"))
    rows.append(("loop per FDM step (plain run, CPU time)", timers_cpu["loop"] / steps * 1e6, "us"))
    rows.append(("loop real-time factor (CPU time)", res.sim_time_s / timers_cpu["loop"], "sim s / CPU s"))
    rows.append(("start-up: world.build (scene, JSBSim load + trim)", setup_s * 1e3, "ms"))

    timers = _Timers()
    res, wall, setup_s, steps = _fly(timers)
    loop_s = wall - setup_s
    jsb = jsbsim_alone_us()
    rows.append(("-- instrumented run, per FDM step --", loop_s / steps * 1e6, "us (all)"))
    rows.append(("  JSBSim run() alone (separate flight)", jsb, "us"))
    accounted = 0.0
    for label, _, _ in PARTS:
        secs = timers.total[label]
        accounted += secs
        rows.append((f"  {label}", secs / steps * 1e6, f"us  ({timers.calls[label]} calls)"))
    rows.append(("  loop body (rest)", (loop_s - accounted) / steps * 1e6, "us"))
    rows.append(("FDM step Python around JSBSim", timers.total[PARTS[0][0]] / steps * 1e6 - jsb, "us"))
    rows.append(("loop cost / JSBSim alone", (loop_s / steps * 1e6) / jsb, "x"))
    return rows
