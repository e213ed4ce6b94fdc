"""`uavloc run SCENARIO.yaml`: fly one scenario headless and write its run folder."""

from __future__ import annotations

from sim.cli.common import table_console

import argparse
import datetime as _dt
import sys
from pathlib import Path

from sim.config.errors import UavlocInputError

# A run that left the flight envelope (ground contact, loss of control, orbit not held, left the
# scene) wrote its outputs but is not a result.
EXIT_FLIGHT_FAILED = 3


def add_parser(sub) -> None:
    p = sub.add_parser(
        "run",
        help="fly a scenario closed loop, headless, writing recording.rrd, metrics.json, samples.csv, plots",
        description="Fly SCENARIO closed loop and write recording.rrd, metrics.json and samples.csv into --out.",
    )
    p.add_argument("scenario", help="scenario YAML file, or the name of one in scenarios/ (e.g. thesis_orbit)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: a new folder under runs/)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario seed")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="override duration_s")
    p.add_argument("--no-render", action="store_true", help="analytic projection + pixel noise instead of rendering")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a scenario key, e.g. --set wind.steady.speed_mps=4 (repeatable)")
    p.add_argument("--no-recording", action="store_true", help="skip the rerun recording")
    p.add_argument("--no-plots", action="store_true", help="skip estimates.png and convergence.png")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary table")
    p.add_argument("--force", action="store_true",
                   help="--out holds an earlier run's files: delete them (only those) and write this run there")
    p.set_defaults(func=main)


def default_out_dir(name: str, parent: str = "runs") -> Path:
    """A new folder ``parent/<name>-<date>-<time>[-k]`` that does not exist yet (``name``
    sanitised: no separators, no ``..``, at most 64 characters)."""
    from sim.cli.outdir import safe_name

    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(parent) / f"{safe_name(name)}-{stamp}"
    out, i = base, 1
    while out.exists():
        out, i = Path(f"{base}-{i}"), i + 1
    return out


def prepare(args) -> tuple:
    from sim.config.scenario import load_scenario

    overrides = list(args.overrides)
    if args.seed is not None:
        if args.seed < 0:
            raise UavlocInputError(f"--seed must be >= 0, got {args.seed}")
        overrides.append(f"seed={args.seed}")
    if args.duration is not None:
        if not args.duration > 0:
            raise UavlocInputError(f"--duration must be positive seconds, got {args.duration}")
        overrides.append(f"duration_s={args.duration}")
    scn = load_scenario(args.scenario, overrides)
    from sim.cli.outdir import check_out_dir
    from sim.output.run_folder import run_files_in
    from sim.config.scenario import resolve_scenario_path
    from sim.world import preflight

    # the scene file, its heightmap and the positions on it are input too: checked before any folder exists
    preflight(scn, source=str(resolve_scenario_path(args.scenario)) + (f" (with --set {', '.join(overrides)})"
                                                                        if overrides else ""))
    out = args.out if args.out is not None else default_out_dir(scn.name)
    check_out_dir(out)
    held = run_files_in(out)
    if held and not getattr(args, "force", False):
        raise UavlocInputError(f"--out {out}: the folder holds another run's files ({', '.join(held)}); "
                               "give a new folder, or add --force to delete those files first")
    return scn, out


def summary_table(metrics: dict, out: Path):
    from rich.table import Table

    t = Table(title=f"{metrics['scenario']} (seed {metrics['seed']}): {out}")
    t.add_column("estimate")
    t.add_column("final error (m)", justify="right")
    t.add_column("after 10 s", justify="right")
    t.add_column("after 50 s", justify="right")
    fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    raw = metrics["raw"]
    t.add_row("raw samples (rms / median / p95)", f"{fmt(raw['rms_error_m'])} / {fmt(raw['median_error_m'])} / "
              f"{fmt(raw['p95_error_m'])}", "", "")
    for name, f in metrics["estimators"].items():
        t.add_row(name, fmt(f["final_error_m"]), fmt(f["error_m_after"]["10"]), fmt(f["error_m_after"]["50"]))
    return t


def main(args: argparse.Namespace) -> int:
    scn, out = prepare(args)
    # Without camera images the recording is written by the worker too. A rendered run keeps it here:
    # Mesa's rasteriser threads use the second core, and the worker replaying every call (the images'
    # JPEG encoding among them) competes with them. 2026-12-19, thesis_orbit: 40 s with whole frames
    # ran at 12-13x real time with the worker, 15x without; 240 s with partial frames, 22-23x with
    # the worker, 21-27x without. No gain, so the simpler path.
    remote_rec = bool(scn.logging.recording and not args.no_recording and args.no_render)
    if not (remote_rec or not args.no_plots):
        return _run(args, scn, out, None)
    from sim.output.output_worker import OutputWorker

    # rerun and matplotlib are imported, and the recording and plots written, by a child process
    # on the other core while this one flies (sim/output/output_worker.py)
    worker = OutputWorker(recording=remote_rec, plots=not args.no_plots)
    try:
        return _run(args, scn, out, worker)
    finally:
        worker.close()


def _run(args: argparse.Namespace, scn, out: Path, worker) -> int:
    import signal

    from rich.console import Console

    from sim.loop import run_scenario
    from sim.output.report import write_scenario_yaml
    from sim.output.run_folder import (
        SampleStream,
        clear_run_files,
        write_metrics,
        write_outputs,
    )

    if getattr(args, "force", False):
        clear_run_files(out)
    out.mkdir(parents=True, exist_ok=True)
    write_scenario_yaml(scn, out, rendered=not args.no_render)  # the scenario as flown (merged, validated), first

    def _sigterm(signum, frame):  # handled like Ctrl-C: outputs written, the recording closed
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second SIGTERM must not cut the writing short
        raise KeyboardInterrupt("SIGTERM")

    try:
        old_term = signal.signal(signal.SIGTERM, _sigterm)
    except ValueError:  # not the main thread
        old_term = None
    stream = SampleStream(out / "samples.csv", [e.name for e in scn.estimators])
    err = Console(stderr=True, quiet=args.quiet)
    recorder = None
    if scn.logging.recording and not args.no_recording:
        kw = dict(application_id=f"uavloc-{scn.name}", image_every_n=scn.logging.image_every_n,
                  jpeg_quality=scn.logging.jpeg_quality, home_lat_lon_alt=(scn.home.lat_deg, scn.home.lon_deg, scn.home.alt_m))
        if args.no_render:
            recorder = worker.recorder(out / "recording.rrd", **kw)
        else:
            from sim.output.recording import Recorder

            recorder = Recorder(out / "recording.rrd", **kw)
    result = None
    try:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.completed:.0f}/"
                      "{task.total:.0f} sim s"), TimeRemainingColumn(), console=err, transient=True,
                      disable=args.quiet) as bar:
            task = bar.add_task(f"{scn.name} seed {scn.seed}", total=scn.duration_s)

            def progress(t, total):
                bar.update(task, completed=t)
                stream.tick()  # rows reach the disk at least once a wall second

            result = run_scenario(scn, render=not args.no_render, recorder=recorder, progress=progress,
                                  on_sample=stream)
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: keep what was produced
        stream.close()
        result = getattr(exc, "uavloc_result", None)
        if result is not None:
            write_outputs(result, out)
            print(f"uavloc run: interrupted at t = {result.sim_time_s:.2f} s; partial outputs in {out}", file=sys.stderr)
            return 130  # said once, here (the top level would add its own "interrupted" line)
        raise
    except Exception as exc:  # keep what was produced, then report
        stream.close()
        result = getattr(exc, "uavloc_result", None)
        if result is not None:
            write_outputs(result, out)
        if isinstance(exc, (UavlocInputError, FileNotFoundError)):
            raise
        where, log = _write_error_log(exc, out)
        print(f"uavloc run: {scn.name} failed at t = {getattr(result, 'sim_time_s', 0.0):.2f} s: "
              f"{type(exc).__name__}: {exc}{where}\n  partial outputs written to {out}; traceback in {log}",
              file=sys.stderr)
        return 1
    finally:
        try:
            stream.close()
        finally:
            if recorder is not None:
                recorder.close()
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term)
    stream.close()
    if not args.no_plots and result.samples:  # drawn in the worker while the outputs are written here
        worker.plot_run(result, out, title=scn.name)
    metrics = write_outputs(result, out, metrics=False)
    if worker is not None:
        worker.wait()
    write_metrics(metrics, out)  # last: a folder without metrics.json is an unfinished run
    if not args.quiet:
        con = table_console()
        con.print(summary_table(metrics, out))
        r = metrics["orbit"]["radius_rms_error_m"]
        why = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in metrics["samples_not_used"].items())
        con.print(f"frames {metrics['frames']}, detections {metrics['detections']}, samples used "
                  f"{metrics['samples_used']}{f' (not used: {why})' if why else ''}, orbit radius rms error "
                  f"{'- (no orbit flown past mission.orbit.settle_s)' if r is None else f'{r:.2f} m'}, "
                  f"real-time factor {metrics['real_time_factor']:.1f}x, termination: {metrics['termination']}")
        if (out / "recording.rrd").exists():
            con.print(f"open the recording with: {_uavloc_command()} view {out}")
    from sim.loop import envelope_failure

    if envelope_failure(result.termination):
        print(f"uavloc run: the flight failed ({result.termination}) at t = {result.sim_time_s:.2f} s; its figures "
              f"are not a result (exit code {EXIT_FLIGHT_FAILED})", file=sys.stderr)
        return EXIT_FLIGHT_FAILED
    return 0


def _write_error_log(exc: BaseException, out: Path) -> tuple[str, str]:
    """Write the failure's traceback to ``out/error.log``: (" (at file:line in function)" of the
    innermost frame, e.g. in a plug-in estimator, or "", the log's path or why it is missing)."""
    import traceback

    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {frames[-1].filename}:{frames[-1].lineno} in {frames[-1].name})" if frames else ""
    log = Path(out) / "error.log"
    try:
        log.parent.mkdir(parents=True, exist_ok=True)
        log.write_text("".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))
    except OSError as err:
        return where, f"(none: could not write {log}: {err})"
    return where, str(log)


def _uavloc_command() -> str:
    """How to type ``uavloc`` here: the bare name when it is on PATH, else the path it was started by
    (e.g. ``.venv/bin/uavloc`` without an activated virtual environment)."""
    import os
    import shutil

    argv0 = sys.argv[0] if sys.argv and sys.argv[0] else ""
    if shutil.which("uavloc") or os.path.basename(argv0) != "uavloc":
        return "uavloc"
    return os.path.relpath(argv0) if not os.path.isabs(argv0) or argv0.startswith(os.getcwd()) else argv0
