"""Output paths: checks of folders and files to write, before anything is computed or written, and
the default run folder's name.

Every command that writes a folder defaults to one scheme, :func:`command_out_dir`:
``runs/<command>-<name>-<date>-<time>/`` (``uavloc run`` ``runs/run-thesis_orbit-...``, ``sweep``
``runs/sweep-wind_attitude-...``, ``compare``, ``budget``, ``study``, ``snapshot``, ``figures``), so
that every output is under ``runs/`` (the one folder git ignores) and ``uavloc report`` takes each.
A rerun without ``--out`` makes a new folder; to resume a stopped command give its folder as
``--out``.

Every subcommand that writes calls :func:`check_out_dir` (a folder) or :func:`check_out_file`
(a file) first, so a path under a file, a read-only folder or a file where a folder is meant is an
input error (exit 2) naming the option and the path, not a traceback after the runs.
"""

from __future__ import annotations

import datetime as _dt
import os
import re
import tempfile
from pathlib import Path

from sim.config.errors import UavlocInputError

NAME_MAX = 64
DISK_MARGIN_BYTES = 1 << 20  # below this much free space a folder's disk counts as full


class DiskFullError(OSError):
    """The disk that holds an output is full (errno ENOSPC): what was written before is kept."""


def disk_full(path, margin_bytes: int = DISK_MARGIN_BYTES) -> bool:
    """True when the disk holding ``path`` (or its nearest existing parent) has less than ``margin_bytes``
    free (``UAVLOC_DISK_FREE_BYTES``, when set, stands for the free space: tests simulate a full disk)."""
    fake = os.environ.get("UAVLOC_DISK_FREE_BYTES")
    if fake is not None:
        return int(fake) < margin_bytes
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        st = os.statvfs(p)
    except OSError:
        return False
    return st.f_bavail * st.f_frsize < margin_bytes


def disk_full_error(path, what: str) -> DiskFullError:
    """The clear error of a full disk under ``path``: what could not be written, and the fix."""
    import errno

    return DiskFullError(
        errno.ENOSPC,
        f"the disk holding {path} is full: {what} could not be written; free some "
        "space and fly the run again (what was written before is kept)",
        str(path),
    )


def safe_name(name: str, fallback: str = "unnamed") -> str:
    """``name`` as one harmless path component: letters, digits, ``.``, ``_``, ``-`` (others
    become ``_``), no leading dots (so no ``..``), at most :data:`NAME_MAX` characters."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).lstrip(".")
    s = s.replace("..", "_")[:NAME_MAX].strip("_.") or fallback
    return s


def default_out_dir(name: str, parent: str = "runs") -> Path:
    """A new folder ``parent/<name>-<date>-<time>[-k]`` that does not exist yet (``name``
    sanitised: no separators, no ``..``, at most 64 characters)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(parent) / f"{safe_name(name)}-{stamp}"
    out, i = base, 1
    while out.exists():
        out, i = Path(f"{base}-{i}"), i + 1
    return out


RUNS_DIR = "runs"  # the parent of every default output folder (.gitignore: /runs/)


def command_out_dir(command: str, name: str | None = None, parent: str = RUNS_DIR) -> Path:
    """The default output folder of ``uavloc COMMAND``: a new ``runs/<command>-<name>-<date>-<time>[-k]``
    (``runs/<command>-<date>-<time>`` without a name), not created here."""
    return default_out_dir(f"{command}-{name}" if name else command, parent)


def resume_hint(command: str, out: Path) -> str:
    """How to go on with a stopped ``command`` in ``out``: the same command with ``--out`` (a default
    folder is new at each run, so a rerun without it starts afresh)."""
    return f"to resume it, rerun the same uavloc {command} command with --out {out}"


def _nearest_existing(p: Path) -> Path:
    p = Path(os.path.abspath(p))
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _writable(folder: Path) -> bool:
    try:  # a real probe: os.access says yes to root on a read-only mount
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def check_out_dir(out: Path, option: str = "--out") -> Path:
    """UavlocInputError unless ``out`` is (or can be created as) a writable folder."""
    out = Path(out)
    for p in (out, *out.parents):  # a symbolic link on the way that leads nowhere (dangling, or a loop)
        if p.is_symlink() and not p.exists():
            where = os.readlink(p)
            why = "loops" if Path(os.path.realpath(p)) == p or where == p.name else f"points to {where}, which does not exist"
            raise UavlocInputError(f"{option} {out}: {p} is a symbolic link that {why}; give a folder path (or fix the link)")
    if out.exists() and not out.is_dir():
        raise UavlocInputError(f"{option} {out}: exists and is not a folder; give a folder path")
    anc = _nearest_existing(out)
    if not anc.is_dir():
        raise UavlocInputError(f"{option} {out}: {anc} is a file, so no folder can be made under it; give another path")
    if not _writable(anc):
        raise UavlocInputError(f"{option} {out}: the folder {anc} is not writable; give a writable path")
    return out


def check_out_file(out: Path, option: str = "--out") -> Path:
    """UavlocInputError unless the file ``out`` can be written (its folder exists or can be made)."""
    out = Path(out)
    if out.is_dir():
        raise UavlocInputError(f"{option} {out}: is a folder; give a file path")
    check_out_dir(out.parent if str(out.parent) else Path("."), option=option)
    return out


def refuse_foreign_folder(out: Path, command: str, option: str = "--out") -> None:
    """The folder rule of every command that takes ``--out``: it writes into an empty (or new) folder or
    into one that holds its own earlier outputs (to resume them, or to replace them with --force, which
    removes only the files that command writes). A folder holding another command's outputs, or files no
    uavloc command wrote (a user's own results.csv, say), is refused, with or without --force: nothing
    the command did not write is ever changed."""
    from sim.output.report import folder_owner

    owner = folder_owner(out)
    if owner in (None, command):
        return
    held = sorted(p.name for p in Path(out).iterdir())[:8]
    what = f"a `uavloc {owner}` folder's outputs" if owner != "files" else "files that no uavloc command wrote"
    raise UavlocInputError(
        f"{option} {out}: holds {what} ({', '.join(held)}{', ...' if len(held) == 8 else ''}); "
        f"uavloc {command} writes only into an empty folder or its own: give another {option} "
        f"(--force replaces only a {command} folder's own files, never another command's or yours)"
    )
