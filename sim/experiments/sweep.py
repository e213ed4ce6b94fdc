"""Parameter sweeps: a grid of scenario overrides x seeds, run in-process or on Dask.

A sweep point is a list of ``key.path=value`` overrides plus a seed; each runs
:func:`sim.loop.run_scenario` (no recording) and yields one row of figures.

The sweep folder is resumable and self-describing (:mod:`sim.harness.resume`, the mechanism every
experiment folder shares):

- ``sweep.json``, the manifest: the scenario document (the merged mapping of the
  file and its ``base:`` chain), the fixed overrides, the grid, the seeds, the
  duration, the camera mode and the versions. Rerunning the same command into
  the folder resumes it; a different sweep into the same folder is refused.
- ``runs.jsonl``: one JSON line per finished run, appended with flush + fsync
  as each run ends (``{"index", "status": "ok" | "failed", "row"}``). On a rerun
  the ``ok`` lines are kept byte for byte and their points skipped; failed and
  interrupted (absent) points are run again. A truncated last line (power cut
  mid-write) is dropped.
- ``results.csv`` (regenerated from ``runs.jsonl`` at most every ``RESULTS_EVERY_S`` of wall time
  while the sweep runs, and at its end or interruption: rewriting it after every one of 1,000
  runs cost the parent O(N^2), ~10 s of CPU taken from the workers),
  ``results.parquet``, ``summary.csv``, ``errors.png``: written to a temporary
  name and renamed, so an interruption never leaves half a file; a rerun into
  a complete folder writes nothing at all.

Workers (Dask or in-process) receive the resolved scenario document, a dict,
never a path: a relative path would be resolved against each worker's cwd.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import signal
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from sim.config.errors import UavlocInputError
from sim.config.yaml_io import parse_yaml_value
from sim.harness.resume import Resumable, ResumableFolder, scene_hashes, versions
from sim.harness.resume import atomic_write as _atomic
from sim.harness.resume import json_safe as _json_safe

MANIFEST = "sweep.json"
MANIFEST_FORMAT = 1
RESULTS_EVERY_S = 2.0


class SweepFailedError(RuntimeError):
    """Every run of a sweep failed; ``results`` holds their rows (the outputs are written)."""

    def __init__(self, message: str, results: pd.DataFrame):
        super().__init__(message)
        self.results = results


@dataclass(frozen=True)
class SweepPoint:
    index: int
    overrides: tuple[str, ...]
    params: tuple[tuple[str, str], ...]  # (key, value text) of the swept keys only
    seed: int


def parse_grid(specs: list[str]) -> list[tuple[str, list[str]]]:
    """``["wind.steady.speed_mps=0,2,4", ...]`` -> [(key, [values])]; a key given twice is an error."""
    grid: list[tuple[str, list[str]]] = []
    for spec in specs:
        key, sep, values = spec.partition("=")
        if values.strip()[:1] in ("[", "{"):
            raise UavlocInputError(
                f"--grid {spec!r}: give the values comma-separated without brackets, e.g. "
                f"--grid {key.strip()}=0,2.24,5 (a value that is itself a list or mapping "
                "cannot be swept from the command line; use a sweep file, docs/sweeps.md)"
            )
        vals = [v.strip() for v in values.split(",") if v.strip()]
        if not sep or not key.strip() or not vals:
            raise UavlocInputError(f"--grid {spec!r}: expected key.path=v1,v2,..., e.g. wind.steady.speed_mps=0,2.24,5")
        grid.append((key.strip(), vals))
    check_grid(grid)
    return grid


def _key_of(assignment: str) -> str:
    return ".".join(p for p in assignment.partition("=")[0].strip().split(".") if p)


def check_grid(grid: list[tuple[str, list[str]]], fixed: tuple[str, ...] = ()) -> None:
    """UavlocInputError if a grid key is given twice, or also as a fixed ``--set``, or repeats a value."""
    seen: set[str] = set()
    fixed_keys = {_key_of(a) for a in fixed}
    for a in fixed:
        parse_yaml_value(a.partition("=")[2], f"--set {a!r}")
    for key, vals in grid:
        k = _key_of(f"{key}=")
        if k in seen:
            raise UavlocInputError(f"--grid {key}: the key is given twice; give all its values in one --grid {key}=v1,v2")
        if k in fixed_keys:
            raise UavlocInputError(f"--grid {key}: the key is also fixed by --set; drop one of them")
        for v in vals:  # broken YAML named by option, not a traceback from the override parser
            parse_yaml_value(v, f"--grid {key}={v}")
        dup = sorted({v for v in vals if vals.count(v) > 1})
        if dup:
            raise UavlocInputError(f"--grid {key}: value(s) {', '.join(dup)} listed twice")
        seen.add(k)


Sample = tuple[tuple[str, str], ...]  # one random point: (key, value text) per sampled key


MAX_SWEEP_RUNS = 100_000  # about a day of 240 s runs on 2 cores; beyond it, split the sweep


def sweep_points(
    grid: list[tuple[str, list[str]]], seeds: list[int], fixed: tuple[str, ...] = (), samples: list[Sample] | None = None
) -> list[SweepPoint]:
    """The points: every grid combination (x every random sample, if any) x every seed, in that order.
    UavlocInputError beyond MAX_SWEEP_RUNS runs (before anything is built: the count is a product)."""
    n = max(1, len(samples or ())) * len(seeds)
    for _, vals in grid:
        n *= len(vals)
    if n > MAX_SWEEP_RUNS:
        sizes = " x ".join([*(str(len(v)) for _, v in grid), *([str(len(samples))] if samples else []), f"{len(seeds)} seeds"])
        raise UavlocInputError(
            f"the sweep has {n:,} runs ({sizes}), more than {MAX_SWEEP_RUNS:,}; give fewer values or seeds, or split it into several sweeps"
        )
    keys = [k for k, _ in grid]
    points = []
    for combo in itertools.product(*(v for _, v in grid)) if grid else [()]:
        for sample in samples if samples else [()]:
            params = tuple(zip(keys, combo)) + tuple(sample)
            for seed in seeds:
                ov = fixed + tuple(f"{k}={v}" for k, v in params) + (f"seed={seed}",)
                points.append(SweepPoint(len(points), ov, params, seed))
    return points


def check_samples(samples: list[Sample], grid: list[tuple[str, list[str]]], fixed: tuple[str, ...] = ()) -> None:
    """UavlocInputError if a sampled key is also a grid key or fixed, or the samples disagree on their keys."""
    if not samples:
        return
    keys = [_key_of(f"{k}=") for k, _ in samples[0]]
    taken = {_key_of(f"{k}=") for k, _ in grid} | {_key_of(a) for a in fixed}
    for k in keys:
        if k in taken:
            raise UavlocInputError(f"random key {k}: the key is also swept by the grid or fixed by --set; drop one")
    for s in samples:
        if [_key_of(f"{k}=") for k, _ in s] != keys:
            raise UavlocInputError("random samples must all give the same keys in the same order")
        for k, v in s:
            parse_yaml_value(v, f"random {k}={v}")


# --- the scenario document --------------------------------------------------------------


def check_seed_count(seeds: int) -> None:
    """UavlocInputError unless an experiment is asked for at least one seed."""
    if seeds < 1:
        raise UavlocInputError(f"--seeds must be >= 1, got {seeds}")


def run_overrides(overrides=(), duration_s: float | None = None) -> tuple[str, ...]:
    """The ``key=value`` overrides every run of an experiment gets: ``overrides``, then the
    duration when one is given (None or 0: the scenario's own ``duration_s``)."""
    return tuple(overrides) + ((f"duration_s={duration_s}",) if duration_s else ())


def experiment_inputs(scenario, seeds: int, overrides=(), duration_s: float | None = None):
    """What every multi-seed experiment starts from: ``(document, source path, fixed overrides)``,
    after checking the seed count (the same checks and messages for study, plan, nees, budget)."""
    check_seed_count(seeds)
    doc, source = scenario_document(scenario)
    return doc, source, run_overrides(overrides, duration_s)


def scenario_document(scenario_path: str | Path) -> tuple[dict, Path]:
    """(the merged mapping of the scenario file and its base chain, with its name set, the resolved path).

    ``scene.file`` given as a path that exists from here is made absolute, so the document means
    the same on every worker.
    """
    from sim.config.scenario import load_raw, resolve_scenario_path

    resolved = resolve_scenario_path(scenario_path)
    doc = load_raw(resolved)
    doc.setdefault("name", resolved.stem)
    scene = doc.get("scene")
    if isinstance(scene, dict) and isinstance(scene.get("file"), str) and Path(scene["file"]).is_file():
        scene["file"] = str(Path(scene["file"]).resolve())
    return doc, resolved


def preflight_once(scn, checked: set, source: str) -> None:
    """:func:`sim.world.preflight` of ``scn`` (the scene, positions on it, the target's path, estimator
    names) unless a scenario with the same of these was checked already (``checked`` keeps their keys):
    every point of a sweep before its first run flies, at a scene build per distinct scene."""
    from sim.world import preflight

    motion = scn.scene.target.motion
    key = (
        scn.scene.model_dump_json(),
        scn.initial.model_dump_json(),
        tuple(e.name for e in scn.estimators),
        scn.duration_s,
        scn.seed if getattr(motion, "kind", None) == "random_walk" else None,
    )
    if key not in checked:
        preflight(scn, source=source)
        checked.add(key)


def scenario_from_document(doc: dict, overrides: tuple[str, ...] | list[str] = (), source: str = "scenario"):
    """Validate ``doc`` with ``key.path=value`` overrides: the same checks and messages as load_scenario."""
    from pydantic import ValidationError

    from sim.config.scenario import Scenario, apply_override, check_keys_read
    from sim.config.schema_base import format_validation

    data = doc
    for assignment in overrides:
        data = apply_override(data, assignment)
    where = source + (f" (with --set {', '.join(overrides)})" if overrides else "")
    try:
        scn = Scenario.model_validate(data)
    except ValidationError as exc:
        raise UavlocInputError(format_validation(where, exc, Scenario)) from None
    check_keys_read(scn, [a.partition("=")[0].strip() for a in overrides], where)  # a swept key must matter
    return scn


# --- one run -----------------------------------------------------------------------------


def _num(v: str):
    try:
        return float(v)
    except ValueError:
        return v


def _base_row(point: SweepPoint) -> dict:
    return {"index": point.index, "seed": point.seed, **{k: _num(v) for k, v in point.params}}


def run_point(scenario_doc: dict, point: SweepPoint, render: bool, truths: bool = False) -> dict:
    """Run one sweep point of the scenario document and flatten its metrics into a row.

    Also used on Dask workers: ``scenario_doc`` is a plain dict (see :func:`scenario_document`).
    A run that raises or ends with ``termination: error: ...`` gives a row whose termination says so.
    ``truths``: the row also has each estimator's final error against every truth of the harness
    (``{name}_final_error_true_m``, ``{name}_final_error_gps_survey_m``: :mod:`sim.harness.scoring`).
    """
    if not isinstance(scenario_doc, dict):
        raise TypeError(f"run_point needs the scenario document (a dict), got {type(scenario_doc).__name__}")
    from sim.harness.scoring import final_errors_by_truth
    from sim.loop import run_scenario
    from sim.output.run_folder import compute_metrics

    row = _base_row(point)
    try:
        scn = scenario_from_document(scenario_doc, point.overrides)
        res = run_scenario(scn, render=render)
        m = compute_metrics(res)
        by_truth = final_errors_by_truth(res) if truths else {}
    except Exception as exc:  # one failed point must not sink the sweep
        row["termination"] = f"error: {type(exc).__name__}: {exc}"
        return row
    row.update(
        detections=m["detections"],
        samples_used=m["samples_used"],
        termination=m["termination"],
        raw_rms_error_m=m["raw"]["rms_error_m"],
        raw_median_error_m=m["raw"]["median_error_m"],
        raw_p95_error_m=m["raw"]["p95_error_m"],
        orbit_radius_rms_error_m=m["orbit"]["radius_rms_error_m"],
        real_time_factor=m["real_time_factor"],
        flight_failed=bool(m.get("flight_failed", False)),
    )
    for name, f in (m.get("estimators", m.get("filters")) or {}).items():
        row[f"{name}_final_error_m"] = f["final_error_m"]
    for truth, errs in by_truth.items():
        for name, e in errs.items():
            row[f"{name}_final_error_{truth}_m"] = e
        row[f"{name}_r95_m"] = f.get("r95_m")
    return row


def row_failed(row: dict) -> bool:
    """The run raised (its row has no figures)."""
    return str(row.get("termination", "")).startswith("error")


def run_status(termination) -> str:
    """What a run's termination makes of its figures, for every experiment alike: ``"error"`` (it raised:
    no figures), ``"flight_failed"`` (the flight left its envelope, ``sim.loop.envelope_failure``: its
    figures are no result and are left out, counted) or ``"ok"``."""
    from sim.loop import envelope_failure

    t = str(termination or "")
    if t.startswith("error"):
        return "error"
    return "flight_failed" if envelope_failure(t) else "ok"


def check_scheduler(address: str, timeout_s: float = 3.0) -> None:
    """UavlocInputError unless something accepts a TCP connection at the Dask ``address``
    (``tcp://host:port`` or ``host:port``) within ``timeout_s``: fail fast, before any run."""
    import socket
    from urllib.parse import urlsplit

    text = str(address).strip()
    u = urlsplit(text if "://" in text else f"tcp://{text}")
    if u.scheme not in ("tcp", "tls") or not u.hostname:
        raise UavlocInputError(f"--scheduler {address!r}: expected tcp://HOST:PORT, e.g. tcp://10.0.0.5:8786")
    try:
        port = u.port or 8786
    except ValueError:
        raise UavlocInputError(f"--scheduler {address!r}: the port is not a number in 0..65535") from None
    hint = "start one (`dask scheduler`) or drop --scheduler to run locally"
    try:
        with socket.create_connection((u.hostname, port), timeout=timeout_s) as sock:
            # A Dask comm writes its handshake as soon as it accepts (8 bytes: the frames' length, then
            # msgpack); a proxy or another server that accepts and stays silent is not a scheduler.
            sock.settimeout(timeout_s)
            head = b""
            while len(head) < 8:
                chunk = sock.recv(8 - len(head))
                if not chunk:
                    break
                head += chunk
    except socket.timeout:
        head = None
    except OSError as exc:
        raise UavlocInputError(
            f"--scheduler {address!r}: no Dask scheduler answers at {u.hostname}:{port} "
            f"({exc or 'timed out'}; waited {timeout_s:g} s); {hint}"
        ) from None
    n = int.from_bytes(head, "little") if head and len(head) == 8 else -1
    if not 0 < n < 1 << 24:
        raise UavlocInputError(
            f"--scheduler {address!r}: something accepts connections at {u.hostname}:{port} but "
            f"sent no Dask handshake within {timeout_s:g} s: not a Dask scheduler; {hint}"
        )


# What a --no-render run imports (sim.loop and what sim.world.build imports lazily): imported in the
# parent before a local cluster forks its workers, so that no worker imports them again.
WARM_MODULES = (
    "jsbsim",
    "pymap3d",
    "sim.loop",
    "sim.world",
    "sim.output.run_folder",
    "sim.config.scenario",
    "sim.ground.station",
    "sim.ground.detector",
    "sim.ground.geolocator",
    "sim.harness.scoring",
    "sim.sensors.analytic_camera",
    "sim.sensors.gimbal",
    "sim.sensors.telemetry",
    "sim.sensors.video_link",
    "sim.scene.raycast",
    "sim.scene.motion",
    "sim.vehicle.fdm",
    "sim.vehicle.envelope",
    "localization.estimators.filters",
)


def start_method() -> str:
    """How a local cluster starts its worker processes: ``fork`` where the platform has it, else ``spawn``.

    Fork gives workers the parent's imported modules for free; Dask's default (spawn) makes every
    worker re-import dask, distributed and the simulator (~1.5 s of CPU each), which on a 2-core
    machine costs as much as a few runs. ``UAVLOC_DASK_START=spawn|forkserver|fork`` overrides it.
    """
    import multiprocessing

    method = os.environ.get("UAVLOC_DASK_START", "").strip()
    if method:
        if method not in multiprocessing.get_all_start_methods():
            raise UavlocInputError(
                f"UAVLOC_DASK_START={method!r}: not a start method here; use one of {', '.join(multiprocessing.get_all_start_methods())}"
            )
        return method
    return "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"


def local_cluster(workers: int):
    """A local Dask cluster of ``workers`` single-threaded processes, started warm (see :func:`start_method`).

    One thread per worker: JSBSim and the renderer are per-process, and the 2 cores are the workers'.
    Dask's statistical profiler (which samples the task's stack every 10 ms, ~10-15 % of a run's
    CPU) is off, and its monitors tick less often: nobody looks at a dashboard during a sweep.
    """
    import importlib

    import dask
    from dask.distributed import LocalCluster

    method = start_method()
    if method == "fork":
        for name in WARM_MODULES:
            importlib.import_module(name)
    with dask.config.set(
        {
            "distributed.worker.multiprocessing-method": method,
            "distributed.worker.profile.enabled": False,
            # one task at a time per (one-thread) worker, none queued behind it (the default 1.1 sends
            # ceil(1.1) = 2): a worker that dies then takes only the task it was running; each death
            # counts against the allowed failures of every task on it, so a queued one could be
            # declared a KilledWorker for another task's crashes. No slower here (the next task
            # comes within ~2 ms; several short runs share a task: task_runs)
            "distributed.scheduler.worker-saturation": 1.0,
            # the event-loop health tick (20 ms), system monitor (500 ms) and memory
            # monitor (100 ms) wake each worker's event loop, which then takes the GIL
            # from the run: ~5 % of its CPU at the defaults
            "distributed.admin.tick.interval": "1s",
            "distributed.admin.system-monitor.interval": "5s",
            "distributed.worker.memory.monitor-interval": "1s",
        }
    ):
        with _workers_ignore_sigint(method) as interrupted, _nanny_polls_fast(), _frozen_for_fork(method == "fork"):
            cluster = LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0"
            )  # a free port: no warning when 8787 is taken
    # The scheduler (in this process) hooks a GC-timing callback into gc.callbacks; a Ctrl-C that lands
    # inside it is printed as "Exception ignored" and lost, and the sweep runs on. Its diagnosis is a
    # log line about long collections: not needed here.
    from distributed.gc import disable_gc_diagnosis

    disable_gc_diagnosis(force=True)
    if interrupted():  # Ctrl-C while the workers started: honoured now that they are up
        _close_quietly(None, cluster)
        raise KeyboardInterrupt
    return cluster


@contextlib.contextmanager
def _frozen_for_fork(forking: bool) -> Iterator[None]:
    """``gc.freeze()`` while the workers are forked, so that their garbage collector leaves the objects
    inherited from this process alone: it no longer walks (and so copies, page by page, as the pages
    are written) the parent's ~150 000 objects. A 40-run sweep of 30 s runs on 2 workers: 1.82x ->
    1.88x the in-process speed (median of 6 alternations, 5 of 6 pairs faster). The parent's objects
    are unfrozen after; when something here had frozen objects already, nothing is touched."""
    import gc

    if not forking or gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


@contextlib.contextmanager
def _nanny_polls_fast(interval_s: float = 0.005) -> Iterator[None]:
    """Inside the block, a starting worker's nanny looks for the worker's "started" message every
    ``interval_s`` instead of Dask's 50 ms (``distributed.nanny.WorkerProcess._init_msg_interval``, no
    setting of its own): a fresh 2-worker cluster is up in ~0.04 s instead of ~0.08 s, about 2 % of a
    40-run sweep of 30 s runs. The old value is restored after (a worker restarted later waits as
    Dask would); a Dask without that attribute is left alone."""
    try:
        from distributed.nanny import WorkerProcess
    except ImportError:  # pragma: no cover (distributed moved it: nothing to speed up)
        yield
        return
    old = getattr(WorkerProcess, "_init_msg_interval", None)
    if not isinstance(old, (int, float)):
        yield
        return
    WorkerProcess._init_msg_interval = min(float(old), interval_s)
    try:
        yield
    finally:
        WorkerProcess._init_msg_interval = old


@contextlib.contextmanager
def _workers_ignore_sigint(method: str) -> Iterator[Callable[[], bool]]:
    """Start processes inside this block so that they never raise KeyboardInterrupt; yields "was Ctrl-C pressed?".

    A terminal's Ctrl-C goes to the whole process group: without this every worker raises
    KeyboardInterrupt in its event loop and prints tracebacks while the parent closes the cluster.
    The parent alone handles Ctrl-C (it closes the cluster, see :func:`_close_quietly`); SIGTERM is
    left alone. A forked worker inherits the handler installed here (it notes the signal in the
    worker, harmlessly, and keeps asyncio from installing its own); a spawned or forkserver one
    inherits only an ignored signal ("SIGINT is translated into KeyboardInterrupt if the parent has
    not changed it"), so with those a Ctrl-C during the start (about a second) is dropped. The
    parent's handler is restored after. Outside the main thread signals cannot be changed: a no-op.
    """
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return
    seen = []
    old = signal.getsignal(signal.SIGINT)
    if old is None or old is signal.SIG_IGN:  # not set from Python, or already ignored: leave it
        yield lambda: False
        return
    signal.signal(signal.SIGINT, (lambda signum, frame: seen.append(signum)) if method == "fork" else signal.SIG_IGN)
    try:
        yield lambda: bool(seen)
    finally:
        signal.signal(signal.SIGINT, old)


_QUIET_LOGGERS = ("distributed", "tornado", "asyncio")


def _quiet_loggers() -> list:
    """Dask's loggers: ``distributed`` and its children (some have their own level), tornado, asyncio."""
    import logging

    names = {n for n in list(logging.root.manager.loggerDict) if n.split(".")[0] in _QUIET_LOGGERS}
    return [logging.getLogger(n) for n in sorted(names | set(_QUIET_LOGGERS))]


def _silence_dask_logs() -> None:
    """Run on each worker of an interrupted local cluster: what it logs while being closed (cancelled
    tasks, closed comms) is no error; it is about to be shut down and never logs again."""
    import logging

    for lg in _quiet_loggers():
        lg.setLevel(logging.CRITICAL + 1)


@contextlib.contextmanager
def _dask_logs_silenced() -> Iterator[None]:
    """The parent's Dask loggers silent inside the block (the shutdown of an interrupted local cluster
    only: a normal run's warnings and errors are logged as ever); their levels restored after."""
    import logging

    loggers = _quiet_loggers()
    old = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, lvl in zip(loggers, old):
            lg.setLevel(lvl)


async def _close_workers(nannies: list, timeout: float) -> None:
    """Close the local workers, each killed after ``0.8 * timeout`` if its run has not returned by then."""
    import asyncio

    await asyncio.gather(*(n.close(timeout=timeout) for n in nannies), return_exceptions=True)


def _close_quietly(client, cluster, worker_grace_s: float = 1.0) -> None:
    """Close ``client`` and the local ``cluster`` at the end of a sweep or after Ctrl-C: in about a
    second, without Dask's chatter (at the end the workers are idle and stop at once).

    After Ctrl-C the runs in progress are abandoned (no row is written for them; rerunning the sweep into its
    folder runs them), so the workers are not waited for: each gets ``worker_grace_s`` to stop, then
    is killed (before, Dask waited 4 s for the run, then killed it, with a warning). The workers are
    told to log nothing more first, and the parent's Dask loggers are silent meanwhile. Ctrl-C is
    ignored while this runs (in the main thread): a second one must not leave the workers behind.
    """
    with _sigint_ignored(), _dask_logs_silenced():
        # Errors are not reported here: whatever fails, the workers exit with this process (they
        # watch it), and the user asked to stop.
        if client is not None:
            with contextlib.suppress(Exception):  # (Client.run hands callback_timeout to Client.sync)
                client.run(_silence_dask_logs, on_error="ignore", callback_timeout=2)
            with contextlib.suppress(Exception):
                client.close(timeout=5)
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.sync(_close_workers, list(cluster.workers.values()), worker_grace_s)
            with contextlib.suppress(Exception):
                cluster.close(timeout=10)


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored inside the block (in the main thread; elsewhere signals cannot be changed)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old if old is not None else signal.SIG_DFL)


_BLAS_LIMITED = False


def single_threaded_blas() -> None:
    """One BLAS (OpenBLAS, MKL) and OpenMP thread in this process from now on (done once per process).

    Runs are single-threaded by design (one per worker, one worker per core); a multi-threaded BLAS in
    each of two workers on two cores makes their threads spin against each other (bias_ls: 4x slower).
    The CLI sets the environment before numpy loads; this covers a process that imported numpy first
    (a notebook, a Dask worker of an outside cluster). The same matrices give the same results with one
    thread as with two here (tests/test_sweep.py)."""
    global _BLAS_LIMITED
    if _BLAS_LIMITED:
        return
    _BLAS_LIMITED = True
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # without threadpoolctl the environment (set by the CLI) is what counts
        return
    threadpool_limits(1)


def _task(fn: Callable, *args):
    """A sweep task on a worker: one BLAS thread there, then ``fn(*args)``."""
    single_threaded_blas()
    return fn(*args)


def _runs_task(fn: Callable, args_list: list[tuple]) -> list:
    """A task of several runs on a worker: ``fn(*args)`` of each in turn, an exception of one returned
    in its place (the others carry on)."""
    single_threaded_blas()
    out = []
    for args in args_list:
        try:
            out.append(fn(*args))
        except Exception as exc:  # noqa: BLE001 (reported per run, as for a task of one)
            out.append(exc)
    return out


TASK_FLIGHT_S = 120.0  # simulated seconds a --no-render sweep task flies at least (task_runs)
MAX_RUNS_PER_TASK = 8


def task_runs(duration_s: float, render: bool) -> int:
    """How many runs of ``duration_s`` one Dask task may fly: 1 for rendered runs (each takes seconds),
    else enough for :data:`TASK_FLIGHT_S` (at most :data:`MAX_RUNS_PER_TASK`). A task costs the sweep a
    few ms whatever it does (the scheduler's and the workers' messages, the gap before a worker's next
    task): ~3 % of a 30 s ``--no-render`` run (~0.1 s), under 1 % of a task flying 120 s."""
    if render or not duration_s > 0:
        return 1
    return max(1, min(MAX_RUNS_PER_TASK, int(TASK_FLIGHT_S // duration_s)))


def task_chunks(n: int, slots: int, most: int) -> list[range]:
    """``range(n)`` cut into consecutive tasks of at most ``most`` runs, shrinking as the work left
    shrinks (guided self-scheduling: a task takes at most the work left / 2 ``slots``), so that the
    last tasks are single runs and the workers finish together. ``most`` 1: one run a task."""
    out, i = [], 0
    while i < n:
        k = max(1, min(most, -(-(n - i) // (2 * max(1, slots)))))
        out.append(range(i, i + k))
        i += k
    return out


def map_unordered(
    fn: Callable, args_list: list[tuple], *, workers: int = 1, scheduler: str | None = None, runs_per_task: int = 1
) -> Iterator:
    """Yield ``(i, fn(*args_list[i]))`` as runs finish: in-process, a local Dask cluster, or ``scheduler``.

    An exception of one run (a crashed worker included) is yielded as ``(i, exc)``, not raised, so
    the other runs carry on; KeyboardInterrupt stops everything. ``runs_per_task`` > 1: short runs go
    to the workers several to a task (:func:`task_chunks`), their results yielded together when the
    task ends; a task that fails as a whole (its worker died, say) is run again one run a task, so
    that a run that kills its worker takes no other run with it. A local cluster, finished or stopped
    early (Ctrl-C, or the caller closing this generator), is shut down by :func:`_close_quietly`: at
    once, without Dask's tracebacks and warnings; a ``scheduler``'s client is closed as usual.
    """
    single_threaded_blas()  # here too: the same results in-process as on the workers, and forked workers inherit it
    if workers <= 1 and scheduler is None:
        for i, args in enumerate(args_list):
            try:
                res = fn(*args)
            except Exception as exc:  # noqa: BLE001 (reported per task)
                res = exc
            yield i, res
        return
    from dask.distributed import Client, as_completed

    cluster = client = None
    try:
        if scheduler is None:
            cluster = local_cluster(workers)  # closed by itself if Ctrl-C comes while it starts
        client = Client(scheduler or cluster)
        slots = workers if scheduler is None else max(1, sum(client.nthreads().values()))
        runs: dict = {}  # future key -> the indices it runs (a range for a task of several)

        def submit(idx):
            if len(idx) == 1:
                fut = client.submit(_task, fn, *args_list[idx[0]], pure=False)
            else:
                fut = client.submit(_runs_task, fn, [args_list[i] for i in idx], pure=False)
            runs[fut.key] = idx
            return fut

        futures = as_completed([submit(idx) for idx in task_chunks(len(args_list), slots, max(1, int(runs_per_task)))])
        for fut in futures:
            idx = runs.pop(fut.key)
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 (one task's failure is reported with the others, not raised)
                if len(idx) > 1:  # the task as a whole: each of its runs again, on its own
                    for i in idx:
                        futures.add(submit(range(i, i + 1)))
                    continue
                res = exc
            if len(idx) == 1:
                yield idx[0], res
            else:
                yield from zip(idx, res)
    finally:
        if cluster is not None:  # a local cluster, stopped or finished: its shutdown is not the user's news
            _close_quietly(client, cluster)  # (Dask's workers may log a closed heartbeat comm as they go)
        elif client is not None:
            client.close()


def iter_results(
    scenario_doc: dict,
    points: list[SweepPoint],
    *,
    render: bool = False,
    workers: int = 1,
    scheduler: str | None = None,
    runs_per_task: int = 1,
) -> Iterator[dict]:
    """Yield result rows of ``points`` as runs finish (a run that raised gives an ``error:`` row);
    ``runs_per_task``: :func:`map_unordered`'s (see :func:`task_runs`)."""
    args = [(scenario_doc, p, render) for p in points]
    for i, res in map_unordered(run_point, args, workers=workers, scheduler=scheduler, runs_per_task=runs_per_task):
        if isinstance(res, BaseException):
            res = {**_base_row(points[i]), "termination": f"error: {type(res).__name__}: {res}"}
        yield res


# --- outputs -----------------------------------------------------------------------------


def flight_failed_mask(df: pd.DataFrame) -> pd.Series:
    """True for rows whose flight left the envelope (``sim.loop.envelope_failure`` of the termination)."""
    from sim.loop import envelope_failure

    if "termination" not in df:
        return pd.Series(False, index=df.index)
    return df["termination"].astype(str).map(envelope_failure).astype(bool)


def summarise(df: pd.DataFrame, keys: list[str], include_flight_failed: bool = False) -> pd.DataFrame:
    """Mean over seeds of every error figure, per grid point. Runs that raised are left out; so are
    runs whose flight failed (ground contact, loss of control, ...) unless ``include_flight_failed``.
    Per grid point ``runs`` counts the runs averaged and ``flight_failed_excluded`` those left out for a
    failed flight (without keys: two extra rows, the count in ``mean``)."""
    if "termination" in df:
        df = df[~df["termination"].astype(str).str.startswith("error")]
    ff = flight_failed_mask(df)
    kept = df if include_flight_failed else df[~ff]
    excluded = df[ff] if not include_flight_failed else df.iloc[:0]
    figures = [c for c in df.columns if c.endswith("_error_m") and c not in keys]  # a swept key may end so too
    if not keys:
        out = kept[figures].agg(["mean", "std"]).T
        out.loc["runs"] = [float(len(kept)), math.nan]
        out.loc["flight_failed_excluded"] = [float(len(excluded)), math.nan]
        return out
    all_points = df.groupby(keys).size().index  # a point whose every flight failed still gets its row
    out = kept.groupby(keys)[figures].mean().reindex(all_points)
    out["runs"] = kept.groupby(keys).size().reindex(all_points).fillna(0).astype(int)
    out["flight_failed_excluded"] = excluded.groupby(keys).size().reindex(all_points).fillna(0).astype(int)
    return out.reset_index()


def intervals(df: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """Per grid point and error figure (the raw statistics and each estimator's final error): the runs,
    the median and the mean, each with its 95 % bootstrap interval over the seeds
    (:func:`sim.harness.stats.bootstrap_interval`; NaN with fewer than 3 runs). Runs that raised and
    flights that failed are left out, as in :func:`summarise`. One row per (grid point, figure)."""
    import numpy as np

    from sim.harness.stats import bootstrap_interval

    ok = df[df["termination"].astype(str).map(run_status) == "ok"] if "termination" in df else df
    figures = [c for c in df.columns if c.endswith("_error_m") and c not in keys]
    groups = ok.groupby(keys) if keys else [((), ok)]
    rows = []
    for vals, g in groups:
        vals = vals if isinstance(vals, tuple) else (vals,)
        for f in figures:
            v = pd.to_numeric(g[f], errors="coerce").dropna().to_numpy(float)
            mlo, mhi = bootstrap_interval(v, "median")
            alo, ahi = bootstrap_interval(v, "mean")
            rows.append(
                {
                    **dict(zip(keys, vals)),
                    "figure": f,
                    "runs": int(v.size),
                    "median_m": float(np.median(v)) if v.size else math.nan,
                    "median_ci95_low_m": mlo,
                    "median_ci95_high_m": mhi,
                    "mean_m": float(v.mean()) if v.size else math.nan,
                    "mean_ci95_low_m": alo,
                    "mean_ci95_high_m": ahi,
                }
            )
    return pd.DataFrame(rows)


_WRAP_CHARS = 80  # errors.png: characters per title / x-label line (the 7 in figure holds ~100 at 9-10 pt)


def errors_figure(df: pd.DataFrame, keys: list[str]):
    """The figure of errors.png: error versus the first swept key, one line per filter; None if nothing to plot.

    The y label is short ("horizontal error (m)"); what the mean is over (the seeds and the other swept
    keys, whose names can be long) is the title, wrapped, so no label outgrows the figure."""
    if not keys or df.empty:
        return None
    figs = ["raw_p95_error_m", "raw_median_error_m"] + [c for c in df.columns if c.endswith("_final_error_m")]
    figs = [c for c in figs if c in df and c not in keys]
    if not figs:
        return None
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = keys[0]
    g = df.groupby(x)[figs].mean()
    title = textwrap.fill(
        f"horizontal error against {x}, mean over seeds" + (f" and {', '.join(keys[1:])}" if keys[1:] else ""), _WRAP_CHARS
    )
    xlabel = textwrap.fill(x, _WRAP_CHARS)
    extra_lines = title.count("\n") + xlabel.count("\n")
    fig, ax = plt.subplots(figsize=(7, 4.5 + 0.16 * extra_lines))
    style = {"marker": "o"} if len(g) <= 12 else {"marker": ".", "linestyle": "none"}  # random x: a scatter
    for c in g.columns:
        ax.plot(g.index, g[c], label=c.replace("_error_m", ""), **style)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("horizontal error (m)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _fit_width(fig, [ax.title, ax.xaxis.label])  # wide glyphs: 80 of them can still overflow 7 in
    return fig


def _fit_width(fig, texts) -> None:
    """Shrink each horizontally centred text of ``texts`` that runs past the figure's left or right edge."""
    renderer = fig.canvas.get_renderer()
    fb = fig.bbox
    shrunk = False
    for t in texts:
        bb = t.get_window_extent(renderer)
        c = 0.5 * (bb.x0 + bb.x1)
        room = 0.98 * min(c - fb.x0, fb.x1 - c)
        if bb.width > 0 and 0.5 * bb.width > room > 0:
            t.set_fontsize(t.get_fontsize() * room / (0.5 * bb.width))
            shrunk = True
    if shrunk:
        fig.tight_layout()


def plot(df: pd.DataFrame, keys: list[str], path: Path) -> Path | None:
    """Write errors.png (:func:`errors_figure`) to ``path``; None if nothing to plot."""
    fig = errors_figure(df, keys)
    if fig is None:
        return None
    import matplotlib.pyplot as plt

    _atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)
    return path


def _frame(rows: list[dict]) -> pd.DataFrame:
    if not rows:
        return pd.DataFrame()
    return pd.DataFrame(rows).sort_values("index").reset_index(drop=True)


# --- manifest (the run log and its rules: sim.harness.resume) ------------------------------------


def _manifest(
    doc: dict,
    source: Path,
    grid,
    seeds,
    fixed,
    duration_s: float,
    render: bool,
    samples: list[Sample] | None = None,
    sweep_file: str | None = None,
) -> dict:
    man = {
        "version": versions(MANIFEST_FORMAT),
        "scenario_source": str(source),
        "scenario": doc,
        "fixed": list(fixed),
        "grid": [[k, list(v)] for k, v in grid],
        "seeds": list(seeds),
        "duration_s": duration_s,
        "render": bool(render),
    }
    if samples:  # absent for grid sweeps: folders written before random sampling existed still resume
        man["samples"] = [[[k, v] for k, v in s] for s in samples]
    if sweep_file is not None:
        man["sweep_file"] = sweep_file
    return man


# The sweep folder: its manifest, what defines the runs (compared on a rerun) and how each is set (for
# the refusal message; "fixed" is the --set overrides and duration), its outputs (what --force deletes).
SPEC = Resumable(
    kind="sweep",
    manifest=MANIFEST,
    compared=("version", "scenario", "fixed", "grid", "seeds", "duration_s", "render", "samples", "scenes"),
    set_by={
        "scenes": "the scene file or its heightmap changed since; restore it to resume",
        "fixed": "--set / --duration",
        "grid": "--grid or the file's grid:",
        "seeds": "--seeds",
        "duration_s": "--duration",
        "render": "--render",
        "samples": "the file's random:",
        "scenario": "the scenario file's contents",
    },
    own_files=("results.csv", "results.parquet", "summary.csv", "intervals.csv", "errors.png"),
    key_field="index",
    opaque=("scenario", "samples", "version", "scenes"),
)


def run_sweep(
    scenario_path: str,
    grid: list[tuple[str, list[str]]],
    seeds: list[int],
    out_dir: Path | None,
    *,
    fixed: tuple[str, ...] = (),
    render: bool = False,
    workers: int = 1,
    scheduler: str | None = None,
    on_row: Callable[[dict], None] | None = None,
    samples: list[Sample] | None = None,
    sweep_file: str | None = None,
    force: bool = False,
    resume: bool = False,
) -> pd.DataFrame:
    """Run (or resume) the grid in ``out_dir``; the DataFrame of every point's row, sorted by index.
    ``out_dir`` None: run every point and write nothing (no manifest, no run log, no results files).

    Before the first run: the grid keys are checked (a key given twice is an error), the scenario is
    built for EVERY point (UavlocInputError naming the file, the override and the key), and the
    manifest is written or compared with the folder's (a different sweep is refused).
    ``on_row`` is called for each row, finished earlier (skipped) or now. ``samples``: random points
    (:mod:`sim.experiments.sweep_spec`), each combined with every grid combination; their keys become
    result columns like the grid's. ``sweep_file`` is recorded in the manifest (not compared).
    ``out_dir`` is a :mod:`sim.harness.resume` folder: ``force`` deletes the sweep's own files there
    first (a fresh start), ``resume`` refuses a folder that holds no sweep to go on with.
    Raises :class:`SweepFailedError` (after writing the outputs) when every run failed.
    """
    check_grid(grid, fixed)
    check_samples(samples or [], grid, fixed)
    if not seeds:
        raise UavlocInputError("a sweep needs at least one seed")
    doc, source = scenario_document(scenario_path)
    points = sweep_points(grid, seeds, fixed, samples)
    first = None
    checked: set = set()
    scene_files: set = set()
    longest_s = 0.0
    for p in points:  # fail fast: bad file, override or grid value, whichever point it is
        scn = scenario_from_document(doc, p.overrides, str(source))
        first = first or scn
        longest_s = max(longest_s, scn.duration_s)
        scene_files.add(scn.scene.file)
        preflight_once(scn, checked, f"{source} (with --set {', '.join(p.overrides)})")
    per_task = task_runs(longest_s, render)  # short runs several to a Dask task
    if out_dir is None:  # nothing written: the rows as they come, then the table
        rows = []
        for row in iter_results(doc, points, render=render, workers=workers, scheduler=scheduler, runs_per_task=per_task):
            rows.append(row := _json_safe(row))
            if on_row is not None:
                on_row(row)
        return _all_failed_check(_frame(rows), source, None)
    out_dir = Path(out_dir)
    manifest = _manifest(doc, source, grid, seeds, fixed, first.duration_s, render, samples, sweep_file)
    manifest["scenes"] = scene_hashes(scene_files)  # a scene changed before a resume is refused, not mixed in
    folder = ResumableFolder.open(out_dir, SPEC, manifest, keys=range(len(points)), force=force, resume=resume, where=str(source))
    rows: dict = dict(folder.done)  # index -> row
    if on_row is not None:
        for i in sorted(rows):
            on_row(rows[i])
    todo = [p for p in points if p.index not in rows]
    keys = [k for k, _ in grid] + ([k for k, _ in samples[0]] if samples else [])
    outputs = [out_dir / n for n in ("results.csv", "results.parquet", "summary.csv")]
    if not todo and all(p.exists() for p in outputs):
        return _frame(list(rows.values()))  # complete: nothing to run, nothing to write

    csv_at = -math.inf
    try:
        if todo:
            import time

            with folder:
                for row in iter_results(doc, todo, render=render, workers=workers, scheduler=scheduler, runs_per_task=per_task):
                    row = folder.append(row["index"], row, ok=not row_failed(row))
                    rows[row["index"]] = row
                    if time.monotonic() - csv_at >= RESULTS_EVERY_S:  # runs.jsonl holds every row already
                        _atomic(out_dir / "results.csv", lambda tmp: _frame(list(rows.values())).to_csv(tmp, index=False))
                        csv_at = time.monotonic()
                    if on_row is not None:
                        on_row(row)
    finally:
        rows = folder.rows()  # the runs its log holds (a Ctrl-C between the log and our own dict counts)
        if rows and (folder.appended or not all(p.exists() for p in outputs)):
            df = _frame(list(rows.values()))
            _atomic(out_dir / "results.csv", lambda tmp: df.to_csv(tmp, index=False))
            _atomic(out_dir / "results.parquet", lambda tmp: df.to_parquet(tmp, index=False))
            _atomic(out_dir / "summary.csv", lambda tmp: summarise(df, keys).to_csv(tmp, index=bool(not keys)))
            _atomic(out_dir / "intervals.csv", lambda tmp: intervals(df, keys).to_csv(tmp, index=False))
            plot(df[~flight_failed_mask(df)], keys, out_dir / "errors.png")  # failed flights: no figures
    return _all_failed_check(_frame(list(rows.values())), source, out_dir)


def _all_failed_check(df: pd.DataFrame, source, out_dir: Path | None) -> pd.DataFrame:
    """``df``, or SweepFailedError (holding it) when every run failed."""
    failed = df[df["termination"].astype(str).str.startswith("error")] if "termination" in df else df.iloc[:0]
    if len(df) and len(failed) == len(df):
        where = f"rows in {out_dir / 'results.csv'}" if out_dir is not None else "rows in the error's .results"
        raise SweepFailedError(
            f"sweep of {source}: all {len(df)} runs failed (first: index {int(failed['index'].iloc[0])}: "
            f"{failed['termination'].iloc[0]}); {where}",
            df,
        )
    return df
