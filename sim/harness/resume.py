"""One resume mechanism for the experiments that fly many runs into a folder: sweep, compare, budget, study.

A resumable folder holds two files of this module's making, and the command's own outputs:

- the **manifest** (``sweep.json``, ``comparison.json``, ``budget_manifest.json``,
  ``study_manifest.json``): the settings that define the runs and the versions, written when the
  folder is started. On a rerun the manifest the command builds now is compared with it, setting by
  setting (:attr:`Resumable.compared`); a difference is refused before any run, naming each setting
  that differs, old -> new, and the option that sets it (:attr:`Resumable.set_by`).
- the **run log**, ``runs.jsonl``: one JSON line per finished run, ``{KEY: key, "status": "ok" |
  "failed", "row": {...}}`` (``KEY`` is ``index`` for a sweep, ``key`` for the others), appended with
  flush + fsync as each run ends. On a rerun the ``ok`` lines are kept byte for byte and their runs
  are not flown again; failed lines, a torn last line (a power cut mid-write), lines whose key is no
  run of the manifest and repeated keys are dropped, so those runs are flown again.

Every other file the command writes there (results.csv, comparison.md, budget.csv, study.json, ...)
is computed from the run log, so an interrupted command rerun with the same arguments gives the same
outputs as an uninterrupted one. The rules every command follows (its ``--help`` says so too):

- rerunning a command with the same arguments into the same ``--out`` resumes it;
- ``--resume`` insists on it: refused when ``--out`` holds nothing of that command to go on with
  (``uavloc compare --resume`` also takes the settings left out from its ``comparison.json``);
- ``--force`` starts afresh: the command's own files in ``--out`` are deleted (nothing else) before its
  first run;
- a folder of an older uavloc that cannot be resumed (no manifest) is refused, named, with the fix:
  another ``--out``, or ``--force``.

Use::

    folder = ResumableFolder.open(out_dir, SPEC, manifest, keys=all_keys, force=..., resume=...)
    todo = [k for k in all_keys if k not in folder.done]
    with folder:
        for key, row in fly(todo):
            folder.append(key, row, ok=...)
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import tempfile
import threading
from collections.abc import Callable, Container, Hashable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim.config.errors import UavlocInputError

LOG = "runs.jsonl"


# --- files -----------------------------------------------------------------------------------


def umask_mode() -> int:
    """The mode a new file gets here (0o666 less the process's umask): mkstemp makes 0o600, which would
    survive the rename and leave outputs unreadable to the user's group (issue #23)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """Write ``path`` through ``write(tmp)`` to a temporary name in the same folder, fsync, rename (the
    file gets the umask's mode, as a plain open() would give it): an interruption never leaves half a file."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, umask_mode())
    tmp_p = Path(tmp)
    try:
        write(tmp_p)
        with open(tmp_p, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_p, path)
    finally:
        if tmp_p.exists():
            tmp_p.unlink()


def write_text(path: Path, text: str) -> None:
    """``text`` into ``path`` atomically (:func:`atomic_write`)."""
    atomic_write(path, lambda tmp: tmp.write_text(text))


def json_safe(x: Any) -> Any:
    """Plain JSON types: NaN and infinities as None (JSON has no NaN), numpy scalars as Python numbers,
    numpy arrays and tuples as lists, mapping keys as text. What a run log line reads back as."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if getattr(x, "ndim", 0) and hasattr(x, "tolist"):  # a numpy array
        return json_safe(x.tolist())
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def package_version() -> str:
    """The installed uavloc's version (manifests record it), or "unknown"."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("uavloc")
    except PackageNotFoundError:
        return "unknown"


def scene_hashes(scene_files) -> dict[str, str]:
    """scene reference -> fingerprint (:func:`sim.scene.scene.scene_fingerprint`: the scene file and its
    heightmap) for every distinct ``scene.file`` in ``scene_files``: recorded in a manifest beside the
    scenario document, so a scene file changed between a run and its resume is refused, not mixed in."""
    from sim.scene.scene import scene_fingerprint

    return {r: scene_fingerprint(r) for r in sorted({str(f) for f in scene_files})}


def versions(manifest_format: int) -> dict:
    """The ``version`` entry of a manifest: its format and the uavloc that wrote it."""
    return {"manifest_format": manifest_format, "uavloc": package_version()}


# --- what a command's folder is --------------------------------------------------------------------


@dataclass(frozen=True)
class Resumable:
    """What makes a command's folder resumable (one constant per command)."""

    kind: str  # the command, in messages: "sweep", "comparison", "budget", "study"
    manifest: str  # the manifest's file name
    compared: tuple[str, ...]  # the manifest keys that define the runs (compared on a rerun)
    set_by: Mapping[str, str]  # manifest key -> the option (or file) that sets it, for the refusal
    own_files: tuple[str, ...] = ()  # the command's outputs besides the manifest and log: what --force deletes
    key_field: str = "key"  # the run key's name in a log line
    opaque: tuple[str, ...] = ()  # settings a refusal names without their values (documents, versions)
    defaults: Mapping[str, Any] = field(default_factory=dict)  # a setting an older manifest lacks: what it meant
    older: tuple[str, ...] = ()  # files of an older uavloc's folder of this command (no manifest: not resumable)
    # setting -> what of it is compared (a path recorded beside a document, say, is not)
    compared_as: Mapping[str, Callable[[Any], Any]] = field(default_factory=dict)
    command: str = ""  # the uavloc subcommand (default: kind)
    # settings recorded since a later uavloc: an older manifest without one is not compared on it
    since_later: tuple[str, ...] = ("scenes",)

    @property
    def files(self) -> tuple[str, ...]:
        """Every file the command writes into its folder."""
        return tuple(dict.fromkeys((self.manifest, LOG, *self.own_files)))

    @property
    def name(self) -> str:
        return self.command or self.kind


def manifest_text(manifest: dict, where: str) -> str:
    """The manifest as the file holds it (sorted keys, 2-space indent); UavlocInputError naming
    ``where`` if it is no JSON (NaN, infinities, non-text keys)."""
    try:
        return json.dumps(manifest, indent=2, sort_keys=True, allow_nan=False) + "\n"
    except (ValueError, TypeError) as exc:
        raise UavlocInputError(
            f"{where}: the scenario cannot be stored as JSON ({exc}); NaN, infinities and non-text keys are not allowed"
        ) from None


def read_manifest(out_dir: Path, spec: Resumable) -> dict | None:
    """The manifest in ``out_dir``, or None when there is none; UavlocInputError if it is unreadable."""
    path = Path(out_dir) / spec.manifest
    if not path.is_file():
        return None
    try:
        man = json.loads(path.read_text())
        if not isinstance(man, dict):
            raise ValueError(f"holds a {type(man).__name__}, not a mapping")
    except (ValueError, UnicodeDecodeError) as exc:
        raise UavlocInputError(
            f"{path}: unreadable {spec.kind} manifest ({exc}); give another --out, or --force to start the {spec.kind} there afresh"
        ) from None
    return man


def difference(key: str, old: dict, new: dict, spec: Resumable, width: int = 70) -> str:
    """``key (the option that sets it): old -> new``, values shortened; an opaque one by name only."""
    how = spec.set_by.get(key)
    label = f"{key} ({how})" if how else key
    if key in spec.opaque:
        return label

    def short(v) -> str:
        t = json.dumps(v, sort_keys=True)
        return t if len(t) <= width else t[: width - 3] + "..."

    return f"{label}: {short(old.get(key))} -> {short(new.get(key))}"


def differing(old: dict, new: dict, spec: Resumable) -> list[str]:
    """The compared settings in which ``new`` differs from ``old`` (a setting ``old`` lacks counts as its
    default; :attr:`Resumable.compared_as` says what of a setting counts)."""

    def value(man: dict, k: str):
        v = man.get(k, spec.defaults.get(k))
        return spec.compared_as[k](v) if k in spec.compared_as else v

    return [k for k in spec.compared if not (k in spec.since_later and k not in old) and value(old, k) != value(new, k)]


class ManifestDiffers(UavlocInputError):
    """The folder holds another run of the command: ``keys`` differ between ``old`` (the folder's) and ``new``."""

    def __init__(self, message: str, keys: list[str], old: dict, new: dict, path: Path):
        super().__init__(message)
        self.keys, self.old, self.new, self.path = keys, old, new, path


def _hashable(key: Any) -> Hashable:
    """A run key as read back from JSON (lists) as a dict key (tuples)."""
    return tuple(_hashable(k) for k in key) if isinstance(key, list) else key


# --- the folder ----------------------------------------------------------------------------------


class ResumableFolder:
    """A command's resumable folder, opened: ``done`` (key -> row of every finished run), ``append``."""

    def __init__(self, out_dir: Path, spec: Resumable, done: dict, started: bool):
        self.out_dir = Path(out_dir)
        self.spec = spec
        self.done: dict[Hashable, dict] = done  # every finished run's row: kept from the log, or appended since
        self.failed: dict[Hashable, dict] = {}  # the rows of runs that failed since the folder was opened
        self.kept = len(done)  # runs finished before this opening
        self.started = started  # True: no earlier run (the manifest was written now)
        self._fh: Any = None

    @property
    def log(self) -> Path:
        return self.out_dir / LOG

    @property
    def manifest_path(self) -> Path:
        return self.out_dir / self.spec.manifest

    @property
    def appended(self) -> int:
        """Runs appended since the folder was opened."""
        return len(self.done) - self.kept + len(self.failed)

    @classmethod
    def open(
        cls,
        out_dir: Path,
        spec: Resumable,
        manifest: dict,
        *,
        keys: Container | None = None,
        force: bool = False,
        resume: bool = False,
        where: str | None = None,
        legacy: Callable[[], Iterable[tuple[Any, dict, bool]]] | None = None,
    ) -> ResumableFolder:
        """Start or resume the command's folder ``out_dir`` for ``manifest``, before any run.

        A new folder (or one without the manifest) gets the manifest; one with it is compared:
        :class:`ManifestDiffers` (a UavlocInputError naming every setting that differs, old -> new, and
        the option that sets it) if it holds another run. ``keys``: the keys of every run of the
        manifest (log lines of other keys are dropped). ``force``: the command's own files
        (:attr:`Resumable.files`) are deleted first. ``resume``: UavlocInputError unless the folder holds
        a manifest (or ``legacy`` runs) to go on with. ``legacy``: when the folder has no run log, the
        runs an older uavloc recorded otherwise, as ``(key, row, ok)``; they become the log.
        Nothing is written before every check passed."""
        out_dir = Path(out_dir)
        text = manifest_text(manifest, where or str(out_dir))
        if resume and force:
            raise UavlocInputError(f"--resume and --force: choose one (--force starts the {spec.kind} afresh)")
        if force and out_dir.is_dir():
            for name in spec.files:
                if (out_dir / name).is_file():
                    (out_dir / name).unlink()
        path, log = out_dir / spec.manifest, out_dir / LOG
        old = read_manifest(out_dir, spec)
        if old is None:
            if log.exists():
                raise UavlocInputError(
                    f"{out_dir}: holds {LOG} but no {spec.manifest}; it is not a {spec.kind} folder this version can resume: "
                    f"give another --out, or --force to start the {spec.kind} there afresh"
                )
            older = [n for n in spec.older if (out_dir / n).exists()]
            if older and legacy is None:
                raise UavlocInputError(
                    f"--out {out_dir}: holds an earlier {spec.kind} written by an older uavloc ({', '.join(older)}; no {spec.manifest}), "
                    f"which cannot be resumed: give another --out, or --force to replace those files"
                )
            if resume and legacy is None:
                raise UavlocInputError(
                    f"--resume: --out {out_dir} holds no {spec.kind} to go on with (no {spec.manifest}); "
                    f"leave out --resume to start one there"
                )
        else:
            new = json.loads(text)
            differ = differing(old, new, spec)
            if differ:
                raise ManifestDiffers(
                    f"{out_dir}: holds a different {spec.kind} (it differs in: {'; '.join(difference(k, old, new, spec) for k in differ)}"
                    f"; see {path}); rerun the original command to resume it, give --force to start it afresh, or give another --out",
                    differ,
                    old,
                    new,
                    path,
                )
        out_dir.mkdir(parents=True, exist_ok=True)
        if old is None:
            write_text(path, text)
        if not log.exists() and legacy is not None:
            lines = [_line(spec, json_safe(k), json_safe(row), ok) for k, row, ok in legacy()]
            if lines:
                write_text(log, "".join(lines))
        kept, dirty = _read_log(log, spec, keys)
        if dirty:  # drop torn, failed and foreign lines; finished lines are rewritten with exactly their bytes
            write_text(log, "".join(line + "\n" for line, _ in kept.values()))
        return cls(out_dir, spec, {k: row for k, (_, row) in kept.items()}, started=old is None)

    def append(self, key: Any, row: dict, ok: bool = True) -> dict:
        """Log one finished run (``ok`` False: it failed, and is flown again by the next rerun): one
        line, flushed and fsync'd. Returns the row as the log holds it (:func:`json_safe`). A Ctrl-C
        (or SIGTERM) that comes meanwhile is delivered after, so that the log and :meth:`rows` (what
        the command writes its tables from when it stops) hold the same runs."""
        k, row = json_safe(key), json_safe(row)
        line = _line(self.spec, k, row, ok)
        h = _hashable(k)
        with _signals_deferred():
            if self._fh is None:
                self._fh = open(self.log, "a", encoding="utf-8")
            self._fh.write(line)
            self._fh.flush()
            os.fsync(self._fh.fileno())
            if ok:
                self.done[h] = row
                self.failed.pop(h, None)
            else:
                self.failed[h] = row
        return row

    def rows(self) -> dict[Hashable, dict]:
        """Every run's row this folder knows: the finished ones and those that failed since it was opened."""
        return {**self.done, **self.failed}

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> ResumableFolder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@contextlib.contextmanager
def _signals_deferred():
    """SIGINT and SIGTERM held back inside the block, then handed to the handlers they had (in the
    main thread; elsewhere signals are the main thread's anyway)."""
    sigs = (signal.SIGINT, signal.SIGTERM)
    old = {s: signal.getsignal(s) for s in sigs}
    if threading.current_thread() is not threading.main_thread() or None in old.values():  # (None: set outside Python)
        yield
        return
    caught: list = []
    for s in sigs:
        signal.signal(s, lambda signum, frame: caught.append((signum, frame)))
    try:
        yield
    finally:
        for s in sigs:
            signal.signal(s, old[s])
        for signum, frame in caught[:1]:  # (a second one meanwhile is the same request)
            handler = old[signum]
            if callable(handler):
                handler(signum, frame)
            elif handler != signal.SIG_IGN:  # the default action: Python's for SIGINT, else the OS's
                signal.raise_signal(signum)


def _line(spec: Resumable, key: Any, row: dict, ok: bool) -> str:
    return json.dumps({spec.key_field: key, "status": "ok" if ok else "failed", "row": row}, allow_nan=False) + "\n"


def _read_log(path: Path, spec: Resumable, keys: Container | None) -> tuple[dict[Hashable, tuple[str, dict]], bool]:
    """(key -> (the exact line, its row) of each finished run, in file order; the file needs rewriting)."""
    if not path.exists():
        return {}, False
    kept: dict[Hashable, tuple[str, dict]] = {}
    raw = path.read_bytes()
    dirty = not raw.endswith(b"\n") and raw != b""
    for ln in raw.split(b"\n"):
        if not ln.strip():
            continue
        try:
            text = ln.decode("utf-8")
            rec = json.loads(text)
            key = _hashable(rec[spec.key_field])
            row, status = rec["row"], rec["status"]
            if not isinstance(row, dict):
                raise TypeError("row")
            hash(key)
        except (ValueError, KeyError, TypeError, UnicodeDecodeError):
            dirty = True  # a torn or foreign line: dropped
            continue
        if (keys is not None and key not in keys) or key in kept:
            dirty = True
            continue
        if status == "ok":
            kept[key] = (text, row)
        else:
            dirty = True  # failed lines are dropped: their runs are flown again
    return kept, dirty
