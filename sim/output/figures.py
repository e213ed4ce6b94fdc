"""README figures from the native rerun viewer, headless (``make figures``, ``uavloc figures``).

The viewer of rerun-sdk (``rerun --headless``, 0.41 and later) runs without a window on a software
Vulkan rasteriser (Mesa's lavapipe, Debian package ``mesa-vulkan-drivers``). ``rerun --headless
--screenshot-to PNG recording.rrd`` alone takes its picture a few frames after start-up, before the
recording has loaded and with the time cursor at the first frame, so the picture is an empty
scene. Instead the viewer is started headless with the recording, and driven through
``rerun.Viewer`` (``rerun.experimental.ViewerClient`` before rerun-sdk 0.47) over its gRPC port: wait until everything is loaded, move the
time cursor to the end of the flight, then ``save_screenshot``.
"""

from __future__ import annotations

import glob
import os
import re
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

VULKAN_PACKAGE = "mesa-vulkan-drivers"
MIN_RERUN = (0, 41)
ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")
DEFAULT_SIZE = (1600, 900)


class FiguresUnavailable(RuntimeError):
    """The headless viewer cannot run here; the message names what to install."""


def vulkan_icds() -> list[str]:
    """Installed Vulkan driver manifests (``VK_ICD_FILENAMES``/``VK_DRIVER_FILES`` win if set)."""
    env = os.environ.get("VK_DRIVER_FILES") or os.environ.get("VK_ICD_FILENAMES")
    if env:
        return [f for f in env.split(os.pathsep) if Path(f).is_file()]
    return sorted(f for d in ICD_DIRS for f in glob.glob(f"{d}/*.json"))


def _rerun_version(exe: Path) -> tuple[int, ...]:
    out = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=30, check=False).stdout
    m = re.search(r"(\d+)\.(\d+)\.(\d+)", out)
    return tuple(int(x) for x in m.groups()) if m else ()


_CLIENT_METHODS = ("connect", "get_state", "set_time", "save_screenshot")


def _viewer_client():
    """rerun's viewer-control class: ``rerun.Viewer`` (rerun-sdk >= 0.47), else the older
    ``rerun.experimental.ViewerClient`` (deprecated in 0.47, same methods); None if neither has them."""
    import rerun

    cls = getattr(rerun, "Viewer", None)
    if cls is None or not all(hasattr(cls, a) for a in _CLIENT_METHODS):
        try:
            from rerun.experimental import ViewerClient as cls
        except ImportError:
            return None
    return cls if all(hasattr(cls, a) for a in _CLIENT_METHODS) else None


def check_headless_viewer() -> Path:
    """The ``rerun`` executable if the headless screenshot can work here, else FiguresUnavailable
    naming the Debian package or the rerun-sdk version needed."""
    from sim.config.errors import UavlocInputError
    from sim.output.viewer import rerun_executable

    try:
        exe = rerun_executable()
    except UavlocInputError as exc:
        raise FiguresUnavailable(str(exc)) from None
    help_text = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=30, check=False).stdout
    version = _rerun_version(exe)
    need = ".".join(map(str, MIN_RERUN))
    missing = [f for f in ("--headless", "--screenshot-to", "--window-size") if f not in help_text]
    client_ok = _viewer_client() is not None
    if missing or not client_ok or (version and version[:2] < MIN_RERUN):
        have = ".".join(map(str, version)) or "unknown"
        what = f"the flag(s) {', '.join(missing)}" if missing else "rerun.Viewer (or rerun.experimental.ViewerClient)"
        raise FiguresUnavailable(
            f"the installed rerun ({exe}, version {have}) lacks {what}: the headless "
            f"screenshot needs rerun-sdk >= {need} (pip install 'rerun-sdk>={need}')"
        )
    if not vulkan_icds():
        raise FiguresUnavailable(
            f"no Vulkan driver found (no ICD manifest in {', '.join(ICD_DIRS)}): the headless rerun viewer "
            f"renders with Vulkan; install Mesa's software driver (lavapipe): sudo apt-get install {VULKAN_PACKAGE}"
        )
    return exe


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def screenshot_recording(
    rrd: str | Path, png: str | Path, *, size: tuple[int, int] = DEFAULT_SIZE, time_s: float | None = None, timeout_s: float = 90.0
) -> Path:
    """Open ``rrd`` in a headless rerun viewer, put the time cursor at ``time_s`` (default: the end of
    the recording's ``sim_time``), paused, and save a screenshot of the whole viewer to ``png``."""
    from sim.output.recording import TIMELINE

    ViewerClient = _viewer_client()

    exe = check_headless_viewer()
    rrd, png = Path(rrd).resolve(), Path(png).resolve()
    if not rrd.is_file():
        raise FileNotFoundError(f"{rrd}: no such recording")
    png.parent.mkdir(parents=True, exist_ok=True)
    port = _free_port()
    env = dict(os.environ, RUST_LOG=os.environ.get("UAVLOC_RERUN_LOG", "error"))  # no log toasts in the picture
    runtime = None
    if not env.get("XDG_RUNTIME_DIR"):
        runtime = tempfile.TemporaryDirectory(prefix="uavloc-xdg-")
        env["XDG_RUNTIME_DIR"] = runtime.name
    cmd = [str(exe), "--headless", "--hide-welcome-screen", "--window-size", f"{size[0]}x{size[1]}", "--port", str(port), str(rrd)]
    log = tempfile.TemporaryFile()  # noqa: SIM115 (closed in the finally below)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=log, start_new_session=True)

    def died() -> FiguresUnavailable:
        log.seek(0)
        tail = log.read().decode(errors="replace").strip().splitlines()[-5:]
        hint = (
            f"; is a Vulkan driver installed (sudo apt-get install {VULKAN_PACKAGE})?"
            if any("adapter" in t.lower() or "vulkan" in t.lower() for t in tail)
            else ""
        )
        return FiguresUnavailable(f"the headless viewer ({' '.join(cmd)}) exited with {proc.returncode}: " + " | ".join(tail) + hint)

    deadline = time.monotonic() + timeout_s
    try:
        client = None
        while client is None:
            if proc.poll() is not None:
                raise died()
            if time.monotonic() > deadline:
                raise FiguresUnavailable(f"the headless viewer did not answer on port {port} within {timeout_s} s")
            try:
                client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
                client.get_state()
            except Exception:  # noqa: BLE001 (not listening yet)
                client = None
                time.sleep(0.3)

        def loaded():
            st = client.get_state()
            recs = [r for r in st.recordings if any(t.name == TIMELINE and t.end is not None for t in r.timelines)]
            return recs[0] if recs and not st.loading else None

        while (rec := loaded()) is None:
            if proc.poll() is not None:
                raise died()
            if time.monotonic() > deadline:
                raise FiguresUnavailable(f"the headless viewer did not finish loading {rrd} within {timeout_s} s")
            time.sleep(0.3)
        end = next(t for t in rec.timelines if t.name == TIMELINE).end
        t_ns = end if time_s is None else int(time_s * 1e9)
        client.set_time(TIMELINE, duration=float(t_ns) / 1e9, play_state="paused")
        time.sleep(1.0)  # let the views fetch and upload what the cursor now shows
        while client.get_state().loading and time.monotonic() < deadline:
            time.sleep(0.3)
        if png.exists():
            png.unlink()
        client.save_screenshot(str(png))
        if not png.is_file() or png.stat().st_size == 0:
            raise FiguresUnavailable(f"the headless viewer wrote no screenshot to {png}")
        return png
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)  # the viewer we started (its own process group)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)
        log.close()
        if runtime is not None:
            runtime.cleanup()


def make_figures(
    out_dir: str | Path = "docs/img",
    *,
    run_dir: str | Path = "runs/figures",
    scenario: str = "thesis_orbit",
    duration_s: float = 60.0,
    recording: str | Path | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
) -> list[Path]:
    """Fly a short demo run (rendered, recorded) into ``run_dir`` unless ``recording`` is given, then
    screenshot its recording into ``out_dir/rerun_viewer.png``; the files written."""
    check_headless_viewer()  # before the flight: fail fast with the package to install
    if recording is None:
        recording = _demo_run(scenario, duration_s, Path(run_dir))
    return [screenshot_recording(recording, Path(out_dir) / "rerun_viewer.png", size=size)]


def _demo_run(scenario: str, duration_s: float, run_dir: Path) -> Path:
    """Fly ``scenario`` rendered for ``duration_s`` with a recording into ``run_dir``; the .rrd path."""
    from sim.config.scenario import load_scenario
    from sim.loop import run_scenario
    from sim.output.recording import Recorder
    from sim.output.run_folder import write_outputs

    scn = load_scenario(scenario, [f"duration_s={duration_s}"])
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / "recording.rrd"
    rec = Recorder(
        path,
        application_id=f"uavloc-{scn.name}",
        image_every_n=scn.logging.image_every_n,
        jpeg_quality=scn.logging.jpeg_quality,
        home_lat_lon_alt=(scn.home.lat_deg, scn.home.lon_deg, scn.home.alt_m),
    )
    try:
        res = run_scenario(scn, render=True, recorder=rec)
    finally:
        rec.close()
    write_outputs(res, run_dir)
    return path
