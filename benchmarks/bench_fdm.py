"""FDM + autopilot speed: simulated seconds per wall second, and per-step costs.

Flies the calm 50 m orbit at 13 m/s (guidance + autopilot at 50 Hz, JSBSim at
100 Hz, the default rates) after a 20 s settling flight.
"""

from __future__ import annotations

import time

from sim.vehicle.autopilot import Autopilot
from sim.vehicle.fdm import ZagiFDM
from sim.vehicle.flight import fly
from sim.vehicle.guidance import Orbit

SIM_S = 120.0


def _setup():
    fdm = ZagiFDM(40.2338, -111.6585, 1387.0, pos_ne_m=(0.0, -50.0), altitude_m=60.0, heading_deg=0.0)
    ap = Autopilot(fdm.trim, fdm_rate_hz=fdm.rate_hz)
    orbit = Orbit((0.0, 0.0), 50.0, 1, 60.0)
    fly(fdm, ap, orbit, 20.0)
    return fdm, ap, orbit


def run() -> list[tuple[str, float, str]]:
    rows: list[tuple[str, float, str]] = []
    t0 = time.perf_counter()
    ZagiFDM(40.2338, -111.6585, 1387.0)
    rows.append(("construct + trim", (time.perf_counter() - t0) * 1e3, "ms"))

    # FDM + autopilot + guidance, the closed loop's inner part
    fdm, ap, orbit = _setup()
    n = int(SIM_S * fdm.rate_hz)
    state = fdm.state
    controls = fdm.controls
    t0 = time.perf_counter()
    for k in range(n):
        if k % ap.decimation == 0:
            controls = ap.compute(orbit.command(state), state)
        state = fdm.step(controls)
    wall = time.perf_counter() - t0
    rows.append((f"FDM {fdm.rate_hz} Hz + autopilot/guidance {ap.rate_hz} Hz", SIM_S / wall, "x real time"))
    rows.append(("  per FDM step (all included)", wall / n * 1e6, "us"))

    # FDM alone through the wrapper (state built every step)
    fdm, ap, orbit = _setup()
    c = fdm.controls
    t0 = time.perf_counter()
    for _ in range(n):
        fdm.step(c)
    wall = time.perf_counter() - t0
    rows.append(("ZagiFDM.step (JSBSim + state)", wall / n * 1e6, "us"))

    # JSBSim alone
    fdm, ap, orbit = _setup()
    run_jsbsim = fdm._fdm.run
    t0 = time.perf_counter()
    for _ in range(n):
        run_jsbsim()
    wall = time.perf_counter() - t0
    rows.append(("JSBSim run() alone", wall / n * 1e6, "us"))
    rows.append(("JSBSim alone", SIM_S / wall, "x real time"))

    # autopilot + guidance alone
    fdm, ap, orbit = _setup()
    state = fdm.state
    m = 20000
    t0 = time.perf_counter()
    for _ in range(m):
        ap.compute(orbit.command(state), state)
    rows.append(("autopilot + orbit guidance cycle", (time.perf_counter() - t0) / m * 1e6, "us"))
    return rows
