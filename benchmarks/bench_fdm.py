"""FDM + autopilot speed against JSBSim alone, and the per-step cost of each part.

The aircraft, wind, rates and orbit are those of thesis_orbit (JSBSim at 100 Hz,
guidance + autopilot at 50 Hz, the gimbal servo every FDM step), flown for 240 s
after a 20 s settling flight. Times are CPU time (time.process_time), the best of
a few repetitions: the machine is shared, and wall time mostly measures the
neighbours. Figures are ratios or per-unit costs.
"""

from __future__ import annotations

import time


SCENARIO = "thesis_orbit"
SIM_S = 240.0
REPEAT = 3


def _world():
    """(the world's FDM, autopilot, gimbal and autopilot decimation, mission), flown 20 s into the scenario."""
    from types import SimpleNamespace

    from sim.config.scenario import load_scenario
    from sim.vehicle.flight import fly
    from sim.world import build

    c = build(load_scenario(SCENARIO), render=False)
    v = c.vehicle
    w = SimpleNamespace(fdm=v.fdm, autopilot=v.autopilot, gimbal=c.gimbal, decimation=c.autopilot_every)
    fly(w.fdm, w.autopilot, c.mission.modes, 20.0)
    return w, c.mission


def _best(fn) -> float:
    best = float("inf")
    for _ in range(REPEAT):
        best = min(best, fn())
    return best


def _cpu(body, *args) -> float:
    c0 = time.process_time()
    body(*args)
    return time.process_time() - c0


def run() -> list[tuple[str, float, str]]:
    rows: list[tuple[str, float, str]] = []
    from sim.vehicle.fdm import ZagiFDM

    c0 = time.process_time()
    ZagiFDM(40.2338, -111.6585, 1387.0)
    rows.append(("construct + trim", (time.process_time() - c0) * 1e3, "ms"))

    w, mission = _world()
    fdm, ap, gimbal = w.fdm, w.autopilot, w.gimbal
    n = int(SIM_S * fdm.rate_hz)
    n_ap = w.decimation
    dt = fdm.dt_s

    def jsbsim_alone():
        run = fdm._fdm.run
        for _ in range(n):
            run()

    def fdm_ap():  # the loop's steps 1-3: autopilot tick, FDM step, gimbal servo
        state, controls = fdm.state, None
        guidance, compute, step, servo = mission.guidance_command, ap.compute, fdm.step, gimbal.step
        for k in range(n):
            if k % n_ap == 0:
                controls = compute(guidance(state), state)
            state = step(controls)
            servo(dt)

    def fdm_only():
        c, step = fdm.controls, fdm.step
        for _ in range(n):
            step(c)

    def gimbal_steps():  # tracker-like: a new command every 20 steps (5 Hz frames)
        for k in range(n):
            if k % 20 == 0:
                gimbal.command(0.3 + 0.01 * (k % 7), 0.8 - 0.005 * (k % 5))
            gimbal.step(dt)

    def gimbal_batched():  # bit-identical: advance_steps(20, dt) per frame interval
        for k in range(0, n, 20):
            gimbal.command(0.3 + 0.01 * (k % 7), 0.8 - 0.005 * (k % 5))
            gimbal.advance_steps(20, dt)

    def gimbal_interval():  # exact over the interval, not bit-identical to 20 steps: advance(20 dt)
        for k in range(0, n, 20):
            gimbal.command(0.3 + 0.01 * (k % 7), 0.8 - 0.005 * (k % 5))
            gimbal.advance(20 * dt)

    state = fdm.state
    m = 20000

    def ap_cycle():
        for _ in range(m):
            ap.compute(mission.guidance_command(state), state)

    def guidance_only():
        for _ in range(m):
            mission.guidance_command(state)

    def state_fields():  # what one autopilot tick makes the lazy state build (position + scalars)
        s = None
        for _ in range(m):
            s = fdm._build_state()
            s.pos_ned_m, s.roll_rad, s.groundspeed_mps, s.yaw_rad, s.course_rad
            getattr(s, "body_rates_rps", None) or s.omega_body_rps  # (older trees: the array)
        return s

    def state_all():
        for _ in range(m):
            s = fdm._build_state()
            s.pos_ned_m, s.vel_ned_mps

    def state_raw():
        for _ in range(m):
            fdm._build_state()

    t_jsb = _best(lambda: _cpu(jsbsim_alone))
    t_loop = _best(lambda: _cpu(fdm_ap))
    t_fdm = _best(lambda: _cpu(fdm_only))
    t_g = _best(lambda: _cpu(gimbal_steps))
    has_advance = hasattr(gimbal, "advance_steps")  # (older trees: not there)
    t_gb = _best(lambda: _cpu(gimbal_batched)) if has_advance else float("nan")
    t_gi = _best(lambda: _cpu(gimbal_interval)) if has_advance else float("nan")
    t_ap = _best(lambda: _cpu(ap_cycle))
    t_gu = _best(lambda: _cpu(guidance_only))
    t_sf = _best(lambda: _cpu(state_fields))
    t_sa = _best(lambda: _cpu(state_all))
    t_sr = _best(lambda: _cpu(state_raw))

    us = 1e6 / n
    rows.append((f"JSBSim alone, {SIM_S:.0f} s at {fdm.rate_hz} Hz", SIM_S / t_jsb, "x real time"))
    rows.append((f"FDM + autopilot/guidance {ap.rate_hz} Hz + gimbal", SIM_S / t_loop, "x real time"))
    rows.append(("  ... relative to JSBSim alone", t_loop / t_jsb, "x JSBSim's cost"))
    rows.append(("per FDM step, all of the above", t_loop * us, "us"))
    rows.append(("  JSBSim run()", t_jsb * us, "us"))
    rows.append(("  ZagiFDM.step around JSBSim (inputs, raw read, lazy state)", (t_fdm - t_jsb) * us, "us"))
    rows.append(("  state fields for one autopilot tick (per tick)", (t_sf - t_sr) / m * 1e6, "us"))
    rows.append(("  all state arrays (per read, e.g. telemetry)", (t_sa - t_sr) / m * 1e6, "us"))
    rows.append(("  guidance (mission -> Orbit) per tick", t_gu / m * 1e6, "us"))
    rows.append(("  autopilot + guidance per tick", t_ap / m * 1e6, "us"))
    rows.append(("  Gimbal.step per FDM step", t_g * us, "us"))
    rows.append(("  Gimbal.advance_steps(20) per FDM step (bit-identical)", t_gb * us, "us"))
    rows.append(("  Gimbal.advance(20 dt) per FDM step (rounding differs)", t_gi * us, "us"))
    return rows
