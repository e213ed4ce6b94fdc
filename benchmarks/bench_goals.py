"""The issue's goal figures, each as a ratio: ``python -m benchmarks goals`` (or ``python -m benchmarks.bench_goals``).

Prints ``figure, measured, goal, met?`` for the goals of the speed issue (#19):

1. the ``--no-render`` loop's real-time factor (240 s of thesis_orbit, start-up included, as
   run_scenario measures it), goal >= 300x;
2. the whole ``uavloc run thesis_orbit --no-render --no-plots --no-recording`` command (a fresh
   process: imports, JSBSim load and trim, 240 s, outputs) against a process that loads the same
   JSBSim model and runs it alone for the same 240 s (24 000 steps), goal <= 6x; and the command as
   typed (recording and plots on), goal <= 8x;
3. rendered 640x480 at 5 Hz with recording (by the output worker, as ``uavloc run`` records):
   real-time factor, goal >= 30x;
4. that rendered run's wall time outside its render stage against the wall time of the
   ``--no-render`` run of (1): what rendering costs besides the pictures, goal <= 1.3; beside it, for
   context, the same with the recording on neither side and on both (the ``--no-render`` run recorded
   by the output worker too); and its bound, the same rendered run with a recorder that costs the
   flight nothing (every call dropped, no child process) but still has the stored images drawn whole;
5. a 40-run ``--no-render`` sweep (30 s runs) on 2 Dask workers against 1 (in-process), goal >= 1.85x
   (dask.distributed imported first: until 2026-12-24 the first of the three pairs also paid that
   one-time import, ~0.4 s, and the median was the lower of the other two);
6. a 1,000-run sweep of 240 s runs, estimated from (1) and (5): minutes, goal <= 8;
7. ``uavloc compare --seeds 20`` (the default table, 1,360 runs) on 2 workers, estimated as 20 times
   a flown 1-seed comparison (conservative: its start-up and its tail are counted 20 times), goal <= 20 min.

Beside figures 1 and 6 it prints a bound, what the figure would be if everything but the named
parts cost nothing: the loop's ceiling (start-up, then the aircraft's steps alone), the sweep's
floor (1,000 ceiling runs at a perfect 2x).

The two sides of each ratio run in the same invocation, interleaved, medians of ``REPEAT``.
``--ceiling``: instead, what two processes give at best here (the 40 runs split over two
independent processes, no Dask), the bound of figure 5. ``--stages``: instead, the stages of one run
of each case of figure 4 (``--no-render``, rendered unrecorded, with the free recorder, recorded).
The machine is shared: expect +-15 %. Total about 5 minutes.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REPEAT = int(os.environ.get("BENCH_REPEAT", "3"))
SWEEP_RUNS, SWEEP_S = 40, 30.0
RENDER_S = 240.0  # as the loop figure and `make demo`: thesis_orbit, 240 s

JSBSIM_ALONE = """
import time
t0 = time.perf_counter()
from sim.vehicle.fdm import ZagiFDM
f = ZagiFDM(40.2338, -111.6585, 1387.0, fdm_rate_hz=100)
run = f._fdm.run
for _ in range(24000):
    run()
"""

UAVLOC = "import sys; from sim.cli import main; sys.argv[0] = 'uavloc'; sys.exit(main())"


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, env=_env(), check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def loop_rtf() -> tuple[float, float]:
    """(real-time factor, wall s) of one 240 s --no-render run of thesis_orbit."""
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario

    res = run_scenario(load_scenario("thesis_orbit", ["duration_s=240"]), render=False)
    return res.sim_time_s / res.wall_time_s, res.wall_time_s


def loop_ceiling() -> tuple[float, float]:
    """(real-time factor, wall s) of the ``--no-render`` loop's ceiling: ``world.build`` of the same 240 s
    run, then only the aircraft's step (JSBSim, guidance and autopilot at 50 Hz) 24 000 times: no
    telemetry, camera, station, gimbal or bookkeeping. Figure 1 cannot exceed it."""
    from sim.config.scenario import load_scenario
    from sim.world import build

    scn = load_scenario("thesis_orbit", ["duration_s=240"])
    t0 = time.perf_counter()
    c = build(scn, render=False)
    step, guidance = c.vehicle.step, c.mission.guidance_command
    for _ in range(int(round(scn.duration_s * scn.aircraft.fdm_rate_hz))):
        step(guidance)
    wall = time.perf_counter() - t0
    c.close()
    return scn.duration_s / wall, wall


def command_ratios() -> tuple[float, float, float]:
    """(plain command / JSBSim alone, as-typed command / JSBSim alone, JSBSim alone s), medians."""
    py = sys.executable
    jsb, plain, typed = [], [], []
    with tempfile.TemporaryDirectory() as d:
        for k in range(REPEAT):
            jsb.append(_wall([py, "-c", JSBSIM_ALONE]))
            plain.append(
                _wall(
                    [
                        py,
                        "-c",
                        UAVLOC,
                        "run",
                        "thesis_orbit",
                        "--no-render",
                        "--no-plots",
                        "--no-recording",
                        "--quiet",
                        "--out",
                        f"{d}/p{k}",
                    ]
                )
            )
            typed.append(_wall([py, "-c", UAVLOC, "run", "thesis_orbit", "--no-render", "--quiet", "--out", f"{d}/t{k}"]))
    j = statistics.median(jsb)
    return statistics.median(plain) / j, statistics.median(typed) / j, j


def rendered(recording: bool = True) -> tuple[float, float]:
    """(real-time factor, wall s outside the render stage) of RENDER_S s rendered, start-up included,
    recorded as ``uavloc run`` records: by the output worker (started first); ``recording=False``:
    not recorded."""
    from sim.config.scenario import load_scenario
    from sim.loop import simulate
    from sim.world import build

    scn = load_scenario("thesis_orbit", [f"duration_s={RENDER_S}"])
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = _flown(scn, render=True, rec_path=Path(d) / "r.rrd" if recording else None, build=build, simulate=simulate)
        wall = time.perf_counter() - t0
    return res.sim_time_s / wall, wall - res.stage_s.get("render", 0.0)


class _FreeRecorder:
    """A recorder that costs the flying process nothing but still has the recorded run's images drawn
    whole: it stores every ``image_every_n``-th image as the real one does (so the renderer draws
    those frames whole), takes the covariances as mirrored (so the harness computes none) and drops
    every call. With it, figure 4 gives its bound: what rendering with the recording costs outside
    the render stage when the recording itself costs the flight nothing (no calls, no child process
    sharing the two cores)."""

    active = True
    mirrors_covariances = True

    def __init__(self, image_every_n: int) -> None:
        self.image_every_n, self.seen = int(image_every_n), 0

    def stores_image(self, ahead: int = 0) -> bool:
        return (self.seen + ahead) % self.image_every_n == 0

    def log_camera(self, *args, **kwargs) -> None:
        self.seen += 1

    def mirror_covariance(self, name, estimator, t_s):
        return None

    def __getattr__(self, name):  # every other call of the recorder role: dropped
        if name.startswith("log_") or name in ("flush", "close"):
            return lambda *a, **k: None
        raise AttributeError(name)


def rendered_free_recording() -> float:
    """Wall s outside the render stage of the rendered run of (3) with :class:`_FreeRecorder`."""
    from sim.config.scenario import load_scenario
    from sim.loop import simulate
    from sim.world import build

    scn = load_scenario("thesis_orbit", [f"duration_s={RENDER_S}"])
    t0 = time.perf_counter()
    res = simulate(build(scn, render=True, recorder=_FreeRecorder(scn.logging.image_every_n)))
    return time.perf_counter() - t0 - res.stage_s.get("render", 0.0)


def stage_rows() -> list[tuple[str, float, float, dict]]:
    """(case, wall s, wall s outside the render stage, stage -> s) of one 240 s run of each case of
    figure 4, the cases alternated ``REPEAT`` times: ``--no-render``, rendered unrecorded, rendered
    with :class:`_FreeRecorder`, rendered and recorded by the output worker."""
    from sim.config.scenario import load_scenario
    from sim.loop import simulate
    from sim.world import build

    scn = load_scenario("thesis_orbit", [f"duration_s={RENDER_S}"])
    cases = {
        "--no-render": lambda d: simulate(build(scn, render=False)),
        "rendered, unrecorded": lambda d: simulate(build(scn, render=True)),
        "rendered, free recorder": lambda d: simulate(build(scn, render=True, recorder=_FreeRecorder(scn.logging.image_every_n))),
        "rendered, recorded": lambda d: _flown(scn, render=True, rec_path=Path(d) / "r.rrd", build=build, simulate=simulate),
    }
    simulate(build(scn, render=True))  # warm: imports, the first EGL context
    out = []
    for _ in range(REPEAT):
        for name, fly in cases.items():
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                res = fly(d)
                wall = time.perf_counter() - t0
            out.append((name, wall, wall - res.stage_s.get("render", 0.0), dict(res.stage_s)))
    return out


def loop_recorded_wall() -> float:
    """Wall s of the ``--no-render`` run of (1) recorded by the output worker, as ``uavloc run`` records."""
    from sim.config.scenario import load_scenario
    from sim.loop import simulate
    from sim.world import build

    scn = load_scenario("thesis_orbit", ["duration_s=240"])
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        _flown(scn, render=False, rec_path=Path(d) / "r.rrd", build=build, simulate=simulate)
        return time.perf_counter() - t0


def _flown(scn, *, render: bool, rec_path, build, simulate):
    """Build and fly ``scn``, recorded to ``rec_path`` by an output worker (None: not recorded)."""
    if rec_path is None:
        return simulate(build(scn, render=render))
    from sim.output.output_worker import OutputWorker

    worker = OutputWorker(recording=True, plots=False)
    try:
        rec = worker.recorder(
            rec_path, image_every_n=scn.logging.image_every_n, jpeg_quality=scn.logging.jpeg_quality, mirror_covariances=render
        )  # (as uavloc run records: sim.harness.run_folder)
        res = simulate(build(scn, render=render, recorder=rec))
        rec.close()  # (the recording finished)
    finally:
        worker.close()
    return res


def compare_minutes() -> float:
    """Minutes of ``uavloc compare --seeds 20`` on 2 workers, estimated as 20 x a flown 1-seed comparison."""
    from sim.experiments.compare import run_comparison

    t0 = time.perf_counter()
    run_comparison(seeds=1, workers=2)
    return 20 * (time.perf_counter() - t0) / 60.0


def sweep_speedup() -> tuple[float, float, float]:
    """(2 workers / 1 worker throughput, 1-worker s, 2-worker s) for SWEEP_RUNS runs of SWEEP_S s, as
    ``uavloc sweep`` runs them (several short runs to a task: ``task_runs``)."""
    from sim.experiments.sweep import iter_results, scenario_document, sweep_points, task_runs

    import dask.distributed  # noqa: F401 (once per process, ~0.4 s: not a sweep's cost, so outside the timing)

    doc, _ = scenario_document("thesis_orbit")
    points = sweep_points([], list(range(1, SWEEP_RUNS + 1)), (f"duration_s={SWEEP_S}",))
    per_task = task_runs(SWEEP_S, render=False)
    t0 = time.perf_counter()
    list(iter_results(doc, points, workers=1, runs_per_task=per_task))
    t1 = time.perf_counter() - t0
    t0 = time.perf_counter()
    list(iter_results(doc, points, workers=2, runs_per_task=per_task))
    t2 = time.perf_counter() - t0
    return t1 / t2, t1, t2


CEILING = """
import sys, time
from sim.experiments.sweep import run_point, scenario_document, sweep_points
doc, _ = scenario_document("thesis_orbit")
points = sweep_points([], list(range(1, int(sys.argv[1]) + 1)), ("duration_s=30",))
run_point(doc, points[0], False)  # warm: imports, first JSBSim load
t = time.perf_counter()
for p in points:
    run_point(doc, p, False)
print(time.perf_counter() - t)
"""


def process_ceiling() -> tuple[float, float, float]:
    """(speed-up, 1-process s, 2-process s): SWEEP_RUNS runs in one process against half of them in
    each of two processes at once, without Dask: what two workers can give on this machine at best."""
    py = sys.executable

    def timed(n: int, copies: int) -> float:
        procs = [
            subprocess.Popen(
                [py, "-c", CEILING, str(n)], cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
            )
            for _ in range(copies)
        ]
        return max(float(p.communicate()[0]) for p in procs)

    one = timed(SWEEP_RUNS, 1)
    two = timed(SWEEP_RUNS // 2, 2)
    return one / two, one, two


def rows() -> list[tuple[str, float, str, bool | None]]:
    """(figure, value, goal, met?) per goal; met None for a bound printed beside its goal's figure."""
    out = []
    rtfs = [loop_rtf() for _ in range(REPEAT)]
    rtf = statistics.median(r[0] for r in rtfs)
    run_s = statistics.median(r[1] for r in rtfs)
    out.append(("--no-render loop real-time factor (240 s)", rtf, ">= 300x", rtf >= 300))
    ceil = [loop_ceiling() for _ in range(REPEAT)]
    ceil_rtf, ceil_s = statistics.median(r[0] for r in ceil), statistics.median(r[1] for r in ceil)
    out.append(("  its ceiling: start-up + the aircraft's steps alone", ceil_rtf, "(bound)", None))
    plain, typed, _ = command_ratios()
    out.append(("uavloc run --no-render --no-plots --no-recording / JSBSim alone", plain, "<= 6x", plain <= 6))
    out.append(("uavloc run --no-render (as typed: recording, plots) / JSBSim alone", typed, "<= 8x", typed <= 8))
    rend = [rendered() for _ in range(REPEAT)]  # medians: one rendered run varies by +-20 % here
    r_rtf, r_out = statistics.median(r[0] for r in rend), statistics.median(r[1] for r in rend)
    out.append((f"rendered 640x480 5 Hz + recording real-time factor ({RENDER_S:.0f} s)", r_rtf, ">= 30x", r_rtf >= 30))
    ratio = r_out / run_s
    out.append(("rendered run outside its render stage / --no-render run (wall)", ratio, "<= 1.3", ratio <= 1.3))
    # the same comparison with the recording on neither side, and on both (what rendering costs besides
    # the pictures when the recording's own cost is not counted on one side only)
    bare = statistics.median(rendered(recording=False)[1] for _ in range(REPEAT))
    out.append(("  the same, recording on neither side", bare / run_s, "(context)", None))
    rec_s = statistics.median(loop_recorded_wall() for _ in range(REPEAT))
    out.append(("  the same, recording on both sides", r_out / rec_s, "(context)", None))
    free = statistics.median(rendered_free_recording() for _ in range(REPEAT))
    out.append(("  its bound: the recording costing the flight nothing (its images still drawn whole)", free / run_s, "(bound)", None))
    sp = statistics.median(sweep_speedup()[0] for _ in range(REPEAT))  # one pair varies 1.5-2.1x here
    out.append((f"sweep of {SWEEP_RUNS} --no-render runs: 2 workers vs 1", sp, ">= 1.85x", sp >= 1.85))
    est_min = 1000 * run_s / max(sp, 1.0) / 60.0
    out.append(("1,000 x 240 s --no-render sweep, 2 workers (estimate, min)", est_min, "<= 8 min", est_min <= 8))
    out.append(("  its floor: 1,000 ceiling runs (row 2), 2 workers at a perfect 2x", 1000 * ceil_s / 2 / 60.0, "(bound)", None))
    cmp_min = compare_minutes()
    out.append(("uavloc compare --seeds 20, 2 workers (20 x a 1-seed comparison, min)", cmp_min, "<= 20 min", cmp_min <= 20))
    return out


def run() -> list[tuple[str, float, str]]:
    """For ``python -m benchmarks goals``."""
    return [(fig if met is None else f"{fig}  [goal {goal}: {'met' if met else 'NOT met'}]", val, "") for fig, val, goal, met in rows()]


def main() -> int:
    if "--ceiling" in sys.argv[1:]:  # not in `make bench`: about 30 s more
        sp, one, two = process_ceiling()
        print(
            f"{SWEEP_RUNS} runs of {SWEEP_S:.0f} s: 1 process {one:.2f} s, 2 processes at once (half each) "
            f"{two:.2f} s: {sp:.2f}x without Dask"
        )
        return 0
    if "--stages" in sys.argv[1:]:  # not in `make bench`: where figure 4's time goes, about 1 minute
        for name, wall, outside, stages in stage_rows():
            parts = ", ".join(f"{k} {v:.3f}" for k, v in stages.items())
            print(f"{name:<24} wall {wall:.3f} s, outside the render stage {outside:.3f} s: {parts}")
        return 0
    res = rows()
    w = max(len(r[0]) for r in res)
    print(f"{'figure':<{w}}  {'measured':>10}  {'goal':>9}  met?")
    for fig, val, goal, met in res:
        print(f"{fig:<{w}}  {val:>10.3g}  {goal:>9}  {'' if met is None else 'yes' if met else 'NO'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
