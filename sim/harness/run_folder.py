"""A run folder's lifecycle as a library call: :func:`fly_to_folder` flies one scenario and writes
what ``uavloc run`` writes; :func:`fly` flies it and writes nothing.

The folder, in the order it is written: the input checks first (the scene, the folder: an input
error raises before anything exists), ``scenario.yaml`` (the scenario as flown), ``samples.csv``
streamed while the run flies (on disk at least once a wall second), ``recording.rrd`` (written by the
output worker, :mod:`sim.output.output_worker`), the plots
(``estimates.png``, ``convergence.png``, drawn by the worker), ``metrics.json`` last and atomically
(a folder without it is an unfinished run). A run that fails part-way keeps its partial outputs and
gets ``error.log`` (the traceback); Ctrl-C (and SIGTERM, when asked for) keeps them too. Neither
function prints or exits: the outcome says what happened (:class:`RunOutcome`).
"""

from __future__ import annotations

import signal
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal

from sim.config.errors import UavlocInputError
from sim.config.scenario import Scenario

Status = Literal["done", "flight_failed", "interrupted", "failed"]
# the command line's exit code per status (sim/cli/__init__.py: 0 done, 1 failed, 3 flight failed, 130)
EXIT_CODES: dict[str, int] = {"done": 0, "failed": 1, "flight_failed": 3, "interrupted": 130}


@dataclass(frozen=True)
class RunOutcome:
    """What one flight produced.

    ``status``: ``done``; ``flight_failed`` (the envelope monitor ended it: ground contact, loss of
    control, orbit not held, left the scene; the outputs are written but are no result);
    ``interrupted`` (Ctrl-C or SIGTERM: partial outputs, ``result`` None if it came before the flight
    started); ``failed`` (an exception part-way: partial outputs and ``error.log``).
    ``result``: the :class:`sim.loop.RunResult` (None when nothing flew); ``metrics``: metrics.json's
    mapping (None when nothing flew); ``out``: the folder (None for :func:`fly`); ``files``: the run
    files in it at the end; ``error``: the exception of a failed run, ``error_at`` where it was
    raised (`` (at file:line in function)`` or ""), ``error_log`` the path of error.log (or why it
    is missing)."""

    status: Status
    result: object | None = None
    metrics: dict | None = None
    out: Path | None = None
    files: tuple[str, ...] = ()
    error: BaseException | None = field(default=None, compare=False)
    error_at: str = ""
    error_log: str = ""

    @property
    def exit_code(self) -> int:
        """``uavloc run``'s exit code for this outcome: 0, 1, 3 or 130."""
        return EXIT_CODES[self.status]

    @property
    def sim_time_s(self) -> float:
        """Simulated seconds flown (0 when nothing flew)."""
        return float(getattr(self.result, "sim_time_s", 0.0))


def check_run_folder(
    scn: Scenario, out: Path, *, force: bool = False, source: str | None = None, option: str = "out", force_option: str = "force=True"
) -> Path:
    """The input checks of a run, before anything is written (UavlocInputError naming ``source``, the
    key or the folder, and the fix): the scene and the positions on it (:func:`sim.world.preflight`),
    ``out`` a writable folder, holding no earlier run's files unless ``force``. ``option`` and
    ``force_option`` name the folder and the override in the messages (the CLI: ``--out``, ``--force``)."""
    from sim.output.outdir import check_out_dir, refuse_foreign_folder
    from sim.output.run_folder import run_files_in
    from sim.world import preflight

    preflight(scn, source=source or f"the scenario {scn.name!r}")
    out = check_out_dir(Path(out), option=option)
    refuse_foreign_folder(out, "run", option=option)
    kept = out / "scenario.yaml"
    src = Path(str(source).split(" (with --set")[0]) if source else None
    if src is not None and kept.is_file() and src.is_file() and kept.resolve() == src.resolve():
        raise UavlocInputError(
            f"{option} {out}: holds the scenario being flown ({kept}), which the run writes as "
            "flown; give another folder (the run never replaces its own input)"
        )
    held = run_files_in(out)
    if held and not force:
        raise UavlocInputError(
            f"{option} {out}: the folder holds another run's files ({', '.join(held)}); "
            f"give a new folder, or add {force_option} to delete those files first"
        )
    return out


def fly(
    scn: Scenario, *, render: bool = True, progress: Callable[[float, float], None] | None = None, source: str | None = None
) -> RunOutcome:
    """Fly ``scn`` and write nothing (no recording, no plots): the outcome's ``result`` and
    ``metrics`` as :func:`fly_to_folder` would give them. ``render``: the rendered camera (else the
    analytic one); ``progress(sim_time_s, duration_s)`` about once per simulated second. Input errors
    raise UavlocInputError (nothing flown); Ctrl-C raises KeyboardInterrupt with the partial
    :class:`sim.loop.RunResult` as ``exc.uavloc_result``; a run that fails part-way is
    ``status="failed"`` with its partial result and ``error``."""
    from sim.loop import envelope_failure, run_scenario
    from sim.output.run_folder import compute_metrics
    from sim.world import check_render, preflight

    preflight(scn, source=source or f"the scenario {scn.name!r}")
    check_render(scn, render, source or f"the scenario {scn.name!r}")
    try:
        result = run_scenario(scn, render=render, progress=progress)
    except (UavlocInputError, FileNotFoundError, KeyboardInterrupt):
        raise
    except Exception as exc:  # noqa: BLE001 (reported in the outcome)
        result = getattr(exc, "uavloc_result", None)
        frames = traceback.extract_tb(exc.__traceback__)
        where = f" (at {frames[-1].filename}:{frames[-1].lineno} in {frames[-1].name})" if frames else ""
        return RunOutcome("failed", result, compute_metrics(result) if result is not None else None, error=exc, error_at=where)
    return RunOutcome("flight_failed" if envelope_failure(result.termination) else "done", result, compute_metrics(result))


def fly_to_folder(
    scn: Scenario,
    out: Path,
    *,
    render: bool = True,
    recording: bool = True,
    plots: bool = True,
    force: bool = False,
    progress: Callable[[float, float], None] | None = None,
    sigterm: bool = False,
    source: str | None = None,
    option: str = "out",
    force_option: str = "force=True",
) -> RunOutcome:
    """Fly ``scn`` and write its run folder ``out``, exactly as ``uavloc run`` does.

    ``render``: the rendered camera (else the analytic one); ``recording``: recording.rrd (when the
    scenario's ``logging.recording`` is on too); ``plots``: estimates.png and convergence.png;
    ``force``: delete an earlier run's files in ``out`` first (only those); ``progress(sim_time_s,
    duration_s)`` about once per simulated second; ``sigterm``: SIGTERM handled like Ctrl-C while
    the run flies (main thread only; the previous handler is restored); ``source``, ``option``,
    ``force_option``: how the input-error messages name the scenario, the folder and the override.

    Input errors raise UavlocInputError (or FileNotFoundError) before anything is written
    (:func:`check_run_folder`); one found while the components are built (a plug-in estimator that
    cannot be imported) raises after scenario.yaml. Anything else that goes wrong part-way is an
    outcome, never an exception: ``failed`` (partial outputs, error.log) or ``interrupted``.
    """
    from sim.world import check_render

    check_render(scn, render, source or f"the scenario {scn.name!r}")  # before anything is written
    out = check_run_folder(scn, out, force=force, source=source, option=option, force_option=force_option)
    # The recording is written by the worker, rendered runs' too. (Until 2026-12-24 a rendered run
    # kept it in this process: on 2026-12-19 the worker's replay, the images' JPEG encoding among them,
    # competed with Mesa's rasteriser threads for the second core and gained nothing. Since round 9
    # made the replay and the pipe cheaper, the worker wins: thesis_orbit rendered as typed, 240 s,
    # 4.7-4.9 s -> 4.3 s, seven alternations.)
    recording = bool(scn.logging.recording and recording)
    if not (recording or plots):
        return _fly(scn, out, None, render=render, recording=recording, plots=plots, force=force, progress=progress, sigterm=sigterm)
    from sim.output.output_worker import OutputWorker

    # rerun and matplotlib are imported, and the recording and plots written, by a child process
    # on the other core while this one flies (sim/output/output_worker.py)
    worker = OutputWorker(recording=recording, plots=plots)
    try:
        return _fly(scn, out, worker, render=render, recording=recording, plots=plots, force=force, progress=progress, sigterm=sigterm)
    finally:
        worker.close()


def _fly(
    scn: Scenario, out: Path, worker, *, render: bool, recording: bool, plots: bool, force: bool, progress, sigterm: bool
) -> RunOutcome:
    from sim.loop import envelope_failure, run_scenario
    from sim.output.report import write_scenario_yaml
    from sim.output.run_folder import SampleStream, clear_run_files, run_files_in, write_metrics, write_outputs

    if force:
        clear_run_files(out)
    out.mkdir(parents=True, exist_ok=True)
    write_scenario_yaml(scn, out, rendered=render)  # the scenario as flown (merged, validated), first

    def _sigterm(signum, frame):  # handled like Ctrl-C: outputs written, the recording closed
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends the process (a writing that hangs)
        raise KeyboardInterrupt("SIGTERM")

    old_term = None
    if sigterm:
        try:
            old_term = signal.signal(signal.SIGTERM, _sigterm)
        except ValueError:  # not the main thread
            old_term = None
    stream = SampleStream(out / "samples.csv", [e.name for e in scn.estimators])
    recorder = None
    if recording:
        kw = dict(
            application_id=f"uavloc-{scn.name}",
            image_every_n=scn.logging.image_every_n,
            jpeg_quality=scn.logging.jpeg_quality,
            home_lat_lon_alt=(scn.home.lat_deg, scn.home.lon_deg, scn.home.alt_m),
        )
        # a rendered run's flight outlasts the worker's replay: its estimators' covariances are computed there
        recorder = worker.recorder(out / "recording.rrd", mirror_covariances=render, **kw)

    def tick(t: float, total: float) -> None:
        stream.tick()  # rows reach the disk at least once a wall second
        if progress is not None:
            progress(t, total)

    def done(status: Status, result, metrics, **err) -> RunOutcome:
        return RunOutcome(status, result, metrics, out, tuple(run_files_in(out)), **err)

    flown = False
    try:
        result = run_scenario(scn, render=render, recorder=recorder, progress=tick, on_sample=stream)
        flown = True
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: keep what was produced
        _close_quietly(stream)
        result = getattr(exc, "uavloc_result", None)
        metrics = _outputs_kept(result, out)
        return done("interrupted", result, metrics)
    except Exception as exc:  # keep what was produced, then report
        _close_quietly(stream)
        result = getattr(exc, "uavloc_result", None)
        metrics = _outputs_kept(result, out)
        if isinstance(exc, (UavlocInputError, FileNotFoundError)):
            raise
        exc = _as_disk_full(exc, out, "samples.csv and the run's other files")
        where, log = _write_error_log(exc, out)
        return done("failed", result, metrics, error=exc, error_at=where, error_log=log)
    finally:
        if not flown:  # (a flown run's stream and recorder are closed below, where their errors count)
            _close_quietly(stream)
            if recorder is not None:
                try:
                    recorder.close()
                except OSError:
                    pass  # the run's own failure is what is reported
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    try:  # the outputs after the flight: a full disk (or another write error) fails the run, files kept
        stream.close()
        if recorder is not None:
            recorder.close(wait=False)  # the child finishes the recording while the outputs are written here
        if plots and result.samples:  # drawn in the worker while the outputs are written here
            worker.plot_run(result, out, title=scn.name)
        metrics = write_outputs(result, out, metrics=False)
        if worker is not None:
            worker.wait()
        write_metrics(metrics, out)  # last: a folder without metrics.json is an unfinished run
    except OSError as exc:
        exc = _as_disk_full(exc, out, "the run's outputs")
        where, log = _write_error_log(exc, out)
        return done("failed", result, None, error=exc, error_at=where, error_log=log)
    return done("flight_failed" if envelope_failure(result.termination) else "done", result, metrics)


def _close_quietly(stream) -> None:
    """Close the samples stream after a failure (its own error, e.g. a full disk, is the failure's echo)."""
    try:
        stream.close()
    except OSError:
        pass


def _outputs_kept(result, out: Path):
    """The outputs of a run that ended early (its metrics), or None when none could be written."""
    from sim.output.run_folder import write_outputs

    if result is None:
        return None
    try:
        return write_outputs(result, out)
    except OSError:  # a full disk: what was written before is kept
        return None


def _as_disk_full(exc: BaseException, out: Path, what: str) -> BaseException:
    """``exc``, or the clear :class:`DiskFullError` when it is (or happened on) a full disk."""
    import errno

    from sim.output.outdir import DiskFullError, disk_full, disk_full_error

    if isinstance(exc, DiskFullError) or not isinstance(exc, OSError):
        return exc
    if exc.errno == errno.ENOSPC or disk_full(out):
        return disk_full_error(out, what)
    return exc


def _write_error_log(exc: BaseException, out: Path) -> tuple[str, str]:
    """Write the failure's traceback to ``out/error.log``: (" (at file:line in function)" of the
    innermost frame, e.g. in a plug-in estimator, or "", the log's path or why it is missing)."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {frames[-1].filename}:{frames[-1].lineno} in {frames[-1].name})" if frames else ""
    log = Path(out) / "error.log"
    try:
        log.parent.mkdir(parents=True, exist_ok=True)
        log.write_text("".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))
    except OSError as err:
        try:
            log.unlink(missing_ok=True)  # no half-written (empty) log left behind
        except OSError:
            pass
        return where, f"(none: could not write {log}: {err})"
    return where, str(log)
