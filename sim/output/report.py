"""One self-contained HTML report (``report.html``) for the folder of any command that writes one.

The kind is told by the files that define it, as the commands write them:

- run: ``metrics.json`` + ``samples.csv`` (``uavloc run``, and ``uavloc figures``' demo run);
- sweep: ``results.csv`` or ``results.parquet`` (``uavloc sweep``, next to ``sweep.json``, ``runs.jsonl``,
  ``summary.csv`` and ``errors.png``);
- study: ``study.json`` (``uavloc study``, next to ``runs.csv``);
- compare: ``comparison.csv`` (``uavloc compare``, next to ``comparison.md`` and ``runs.csv``);
- budget: ``budget.csv`` (``uavloc budget``, next to ``budget.md``, ``budget.png`` and ``runs.csv``);
- snapshot: ``camera.png`` + ``top.png`` (``uavloc snapshot``).

``runs.csv`` alone defines nothing: ``uavloc study``, ``compare`` and ``budget`` all write one; a folder
of one of them stopped before its defining file is named as such, with how to finish it.

No section is left silently empty: one that cannot be filled says why (``<p class="note">``).

Figures are matplotlib PNGs embedded as base64 ``data:`` URIs, so the page
has no external references. Nothing here reruns a simulation; the
sensitivity predictions (thesis ch. 4: Gamma and the Monte Carlo r95) are
evaluated with :mod:`localization.sensitivity` at the conditions of each
run or grid point, where the scenario is known.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from sim.config.errors import UavlocInputError


class _LazyPandas:
    """``pd``, imported on first use: `uavloc run` needs only write_scenario_yaml from here."""

    def __getattr__(self, name):
        import pandas

        return getattr(pandas, name)


pd = _LazyPandas()

REPORT_NAME = "report.html"
_FLOWN_HEAD = "# The scenario as flown"  # the first line of a run folder's scenario.yaml
SCENARIO_NAME = "scenario.yaml"
# Sweep result columns that are figures, not swept keys.
_SWEEP_FIXED = {
    "index",
    "seed",
    "detections",
    "samples_used",
    "termination",
    "raw_rms_error_m",
    "raw_median_error_m",
    "raw_p95_error_m",
    "orbit_radius_rms_error_m",
    "real_time_factor",
    "flight_failed",
}
MC_SAMPLES = 20_000
RESULTS_EVERY_S = 2.0  # sim.experiments.sweep.RESULTS_EVERY_S (a test holds them equal)
HEAT_MAX_VALUES = 12  # a heat map's axis: at most this many values (random samples get none)

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;max-width:1100px;color:#222;
padding:0 1em}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}th{background:#f2f2f2}
td.l,th.l{text-align:left}figure{margin:1em 0}figcaption{font-size:.85em;color:#555}
img{max-width:100%;height:auto}pre{background:#f7f7f7;padding:.8em;overflow:auto;font-size:.8em}
.note{color:#8a5a00;background:#fff6e0;padding:.4em .8em;border-left:3px solid #e0a000}
nav a{margin-right:1em}
"""


# ---------------------------------------------------------------------- scenario.yaml


def scenario_yaml(scenario) -> str:
    """The scenario as flown (every key, defaults filled in), as YAML text."""
    import yaml

    return yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False)


def write_scenario_yaml(scenario, out_dir: Path, *, rendered: bool | None = None) -> Path:
    """Write ``out_dir/scenario.yaml`` (for ``uavloc run`` to call next to metrics.json). ``rendered``
    (when known) heads the file with the comment of how to fly it again: the camera is a command-line
    choice, not a scenario key."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / SCENARIO_NAME
    head = ""
    if rendered is not None:
        how = (
            "rendered camera: `uavloc run scenario.yaml` flies it again"
            if rendered
            else "analytic camera: `uavloc run scenario.yaml --no-render` flies it again"
        )
        head = f"{_FLOWN_HEAD}, with the {how} (the same samples for the same seed).\n"
    path.write_text(head + scenario_yaml(scenario))
    return path


def _load_scenario(path_or_name, overrides=()):
    """A scenario by name or path, or from a sweep manifest's resolved document (a mapping)."""
    if isinstance(path_or_name, dict):
        from sim.experiments.sweep import scenario_from_document

        return scenario_from_document(path_or_name, list(overrides), source="sweep.json")
    from sim.config.scenario import load_scenario

    return load_scenario(path_or_name, list(overrides))


# ---------------------------------------------------------------------- HTML building


@dataclass
class _Page:
    title: str
    sections: list[tuple[str, str, str]] = field(default_factory=list)  # (id, heading, html body)

    def add(self, sid: str, heading: str, body: str) -> None:
        self.sections.append((sid, heading, body))

    def render(self) -> str:
        nav = " ".join(f'<a href="#{s}">{html.escape(h)}</a>' for s, h, _ in self.sections)
        parts = [
            "<!DOCTYPE html>",
            '<html lang="en">',
            "<head>",
            '<meta charset="utf-8">',
            '<meta name="viewport" content="width=device-width, initial-scale=1">',
            f"<title>{html.escape(self.title)}</title>",
            f"<style>{_CSS}</style>",
            "</head>",
            "<body>",
            f"<h1>{html.escape(self.title)}</h1>",
            f"<nav>{nav}</nav>",
        ]
        for sid, heading, body in self.sections:
            parts.append(f'<section id="{sid}">\n<h2>{html.escape(heading)}</h2>\n{body}\n</section>')
        parts += ["</body>", "</html>", ""]
        return "\n".join(parts)


def _p(text: str, cls: str | None = None) -> str:
    c = f' class="{cls}"' if cls else ""
    return f"<p{c}>{html.escape(text)}</p>"


def _fmt(v, digits: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return "-" if not math.isfinite(float(v)) else f"{float(v):.{digits}f}"
    return str(v)


def _table(header: list[str], rows: list[list[Any]], left_cols: int = 1) -> str:
    def cell(tag, v, k):
        cls = ' class="l"' if k < left_cols else ""
        return f"<{tag}{cls}>{html.escape(_fmt(v))}</{tag}>"

    head = "<tr>" + "".join(cell("th", h, k) for k, h in enumerate(header)) + "</tr>"
    body = "\n".join("<tr>" + "".join(cell("td", v, k) for k, v in enumerate(r)) + "</tr>" for r in rows)
    return f"<table>\n<thead>{head}</thead>\n<tbody>\n{body}\n</tbody>\n</table>"


def _df_table(df: pd.DataFrame, left_cols: int = 1, max_rows: int = 500) -> str:
    note = ""
    if len(df) > max_rows:
        note = _p(f"first {max_rows} of {len(df)} rows")
        df = df.head(max_rows)
    return _table([str(c) for c in df.columns], df.values.tolist(), left_cols) + note


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(data: bytes, caption: str, alt: str | None = None) -> str:
    """PNG bytes as an embedded ``<figure>``."""
    b64 = base64.b64encode(data).decode("ascii")
    a = html.escape(alt or caption, quote=True)
    return f'<figure><img alt="{a}" src="data:image/png;base64,{b64}"><figcaption>{html.escape(caption)}</figcaption></figure>'


def _figure(fig, caption: str, alt: str | None = None) -> str:
    """A matplotlib figure as an embedded PNG ``<figure>``; the figure is closed."""
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    b64 = base64.b64encode(buf.getvalue()).decode("ascii")
    a = html.escape(alt or caption, quote=True)
    return f'<figure><img alt="{a}" src="data:image/png;base64,{b64}"><figcaption>{html.escape(caption)}</figcaption></figure>'


# ---------------------------------------------------------------------- detection


# The files each command writes into its folder (sim/cli/*.py, sim/experiments/*.py).
RUN_FILES = ("metrics.json", "samples.csv")  # uavloc run (both needed)
SWEEP_RESULTS = ("results.csv", "results.parquet")  # uavloc sweep (either: what the sweep report reads)
SWEEP_MARKERS = ("sweep.json", "runs.jsonl")  # uavloc sweep: its manifest and run log
STUDY_FILE = "study.json"  # uavloc study --out (with runs.csv)
COMPARE_FILES = ("comparison.csv", "comparison.md")  # uavloc compare (with runs.csv)
BUDGET_FILES = ("budget.csv", "budget.md", "budget.png")  # uavloc budget (with runs.csv)
# The manifests of the resumable folders (sim.harness.resume) besides sweep.json: each beside a runs.jsonl,
# so the run log alone tells no command (a log without any manifest is an older sweep's)
COMPARE_MANIFEST = "comparison.json"  # sim.experiments.compare.MANIFEST
BUDGET_MANIFEST = "budget_manifest.json"  # sim.experiments.budget.MANIFEST
STUDY_MANIFEST = "study_manifest.json"  # sim.experiments.study.MANIFEST
# The header of the runs.csv each command writes: told apart when runs.csv is all a folder holds.
_COMPARE_RUNS_HEAD = ["row", "method", "estimator", "seed"]  # sim.cli.compare.RUNS_COLUMNS
_BUDGET_RUNS_HEAD = ["case", "seed"]  # sim.experiments.budget: one row per (case, seed)
_STUDY_RUNS_HEAD = ["seed", "reject_crosswind_deg"]  # sim.experiments.study: one row per (seed, rejection)
SNAPSHOT_FILES = ("camera.png", "top.png")  # uavloc snapshot
_SUPPORTED = "`uavloc report` makes reports of run, sweep, study, compare, budget and snapshot folders"


def _runs_csv_head(f: Path) -> list[str]:
    try:
        with open(f / "runs.csv", encoding="utf-8", errors="replace") as fh:
            return [c.strip() for c in fh.readline().strip().split(",")]
    except OSError:
        return []


def _read_mapping(path: Path, fix: str) -> dict:
    """The JSON mapping in ``path``; UavlocInputError naming the file, what is wrong and ``fix`` when it is
    half-written, not JSON or not a mapping."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UavlocInputError(f"{path}: unreadable ({type(exc).__name__}: {exc}); {fix}") from None
    if not isinstance(data, dict):
        raise UavlocInputError(f"{path}: holds a {type(data).__name__}, not the mapping uavloc writes; {fix}")
    return data


def folder_owner(folder: Path) -> str | None:
    """Whose outputs ``folder`` holds: ``"run"``, ``"sweep"``, ``"study"``, ``"compare"`` or ``"budget"`` (by the
    files that define each command's folder; a runs.csv by its header), ``"files"`` for files none of them
    wrote, None when it does not exist or is empty. Every command that takes ``--out`` asks this first
    (:func:`sim.output.outdir.refuse_foreign_folder`)."""
    f = Path(folder)
    if not f.is_dir() or not any(f.iterdir()):
        return None
    kind = _defining_kind(f)
    if kind in (None, "files"):
        return "files"
    if kind == "run" and (f / SCENARIO_NAME).is_file() and not _flown_scenario(f / SCENARIO_NAME):
        return "files"  # a scenario.yaml of the user's own (a run's says it is the scenario as flown)
    return kind


def _flown_scenario(path: Path) -> bool:
    """``path`` is a run's scenario.yaml (:func:`write_scenario_yaml`: its first line says so)."""
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            return fh.readline().startswith(_FLOWN_HEAD)
    except OSError:
        return False


def _defining_kind(f: Path) -> str | None:
    """The command whose defining files ``f`` holds (see :func:`folder_owner`), or "files"."""
    has = lambda name: (f / name).is_file()  # noqa: E731 (a local shorthand)
    if has(STUDY_FILE) or has(STUDY_MANIFEST):
        return "study"
    if has("sweep.json"):
        return "sweep"
    if any(has(n) for n in (*COMPARE_FILES, COMPARE_MANIFEST)):
        return "compare"
    if any(has(n) for n in (*BUDGET_FILES, BUDGET_MANIFEST)):
        return "budget"
    if any(has(n) for n in (*RUN_FILES, "scenario.yaml", "recording.rrd")):
        return "run"
    if has("runs.jsonl"):  # a run log without a manifest: an older sweep's
        return "sweep"
    if has("runs.csv"):
        head = _runs_csv_head(f)
        for kind, want in (("compare", _COMPARE_RUNS_HEAD), ("budget", _BUDGET_RUNS_HEAD), ("study", _STUDY_RUNS_HEAD)):
            if head[: len(want)] == want:
                return kind
    return "files"


def folder_kind(folder: Path) -> str:
    """``"run"``, ``"sweep"``, ``"study"``, ``"compare"``, ``"budget"`` or ``"snapshot"`` from the files that
    define each kind in ``folder``.

    FileNotFoundError if ``folder`` is not a folder; :class:`UavlocInputError` for a command's folder
    stopped before its defining file was written (named as such, with how to finish it) and for a folder
    none of the kinds fits.
    """
    f = Path(folder)
    if not f.is_dir():
        raise FileNotFoundError(f"{f}: no such folder; pass a run, sweep, study, compare, budget or snapshot folder")
    has = lambda name: (f / name).is_file()  # noqa: E731 (a local shorthand)
    if all(has(n) for n in RUN_FILES):
        return "run"
    if any(has(n) for n in SWEEP_RESULTS):
        return "sweep"
    if has(STUDY_FILE):
        return "study"
    if has("comparison.csv"):
        return "compare"
    if has("budget.csv"):
        return "budget"
    if all(has(n) for n in SNAPSHOT_FILES):
        return "snapshot"
    owner = folder_owner(f)
    if owner == "sweep":
        total = _sweep_total(f)
        done = _log_lines(f / "runs.jsonl")
        of = f"{done} of {total}" if total is not None else f"{done}"
        raise UavlocInputError(
            f"{f}: a `uavloc sweep` folder with no results yet (no results.csv / results.parquet; {of} runs finished "
            "in its runs.jsonl); rerun the same uavloc sweep command with --out pointing here to resume it, then report it"
        )
    if owner == "compare":
        raise UavlocInputError(
            f"{f}: a stopped `uavloc compare` folder (comparison.csv and comparison.md are written when the "
            f"comparison ends): {_SUPPORTED} once they are written. Finish it with uavloc compare "
            f"--resume --out {f} (its comparison.json keeps the settings) to get its table, comparison.md"
        )
    if owner in ("budget", "study") or has("runs.csv"):
        if owner == "budget":
            what = "a `uavloc budget` folder without its budget.csv, budget.md and budget.png (a stopped budget: rerun it with --out here)"
        elif owner == "study":
            what = "a `uavloc study` folder without its study.json (uavloc study writes both; the study report needs study.json)"
        else:
            what = (
                "a folder with a runs.csv but none of the files that define a folder kind (uavloc study, "
                "compare and budget all write a runs.csv)"
            )
        raise UavlocInputError(
            f"{f}: {what}; {_SUPPORTED}: a run folder (metrics.json + samples.csv), a sweep folder (results.csv), "
            "a study folder (study.json), a compare folder (comparison.csv), a budget folder (budget.csv) or a "
            "snapshot folder (camera.png + top.png)"
        )
    raise UavlocInputError(
        f"{f}: not a run folder (metrics.json + samples.csv), a sweep folder (results.csv), a study folder (study.json), "
        "a compare folder (comparison.csv), a budget folder (budget.csv) nor a snapshot folder (camera.png + top.png); " + _SUPPORTED
    )


def _log_lines(path: Path) -> int:
    """The distinct runs a run log (runs.jsonl) holds, one complete JSON line each: the runs finished (0
    without one; a torn last line is not counted)."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return 0
    keys = set()
    for line in text.splitlines():
        try:
            entry = json.loads(line)
        except ValueError:
            continue
        if isinstance(entry, dict):
            keys.add(json.dumps(entry.get("index", entry.get("key")), sort_keys=True))
    return len(keys)


def _sweep_total(folder: Path) -> Optional[int]:
    """The runs a sweep folder's manifest plans (grid combinations x random samples x seeds), None unknown."""
    try:
        m = json.loads((folder / "sweep.json").read_text())
        n = max(1, len(m.get("samples") or ())) * len(m["seeds"])
        for _, vals in m.get("grid", ()):
            n *= len(vals)
        return int(n)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def write_report(folder: str | Path, *, scenario: str | None = None, out: str | Path | None = None, screenshot: bool = True) -> Path:
    """Write the report of ``folder`` to ``out`` (default ``folder/report.html``); returns its path.

    ``scenario``: the scenario (file or name) a sweep or study flew, for the
    sensitivity predictions, when the folder does not say. ``screenshot``: a run report embeds the
    viewer's picture of the run's recording (``uavloc figures``, headless) when it can be taken here.
    """
    folder = Path(folder)
    kind = folder_kind(folder)
    makers = {
        "run": lambda f, s: _run_report(f, s, screenshot=screenshot),
        "sweep": _sweep_report,
        "study": _study_report,
        "compare": _compare_report,
        "budget": _budget_report,
        "snapshot": _snapshot_report,
    }
    page = makers[kind](folder, scenario)
    path = Path(out) if out is not None else folder / REPORT_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page.render(), encoding="utf-8")
    return path


# ---------------------------------------------------------------------- sensitivity prediction


def orbit_nominal(scn, gimbal_az_deg=None, gimbal_el_deg=None, roll_deg=None, pitch_deg=None):
    """Chapter-4 nominal conditions for ``scn``: the flown medians where given, else the ideal orbit.

    Ideal orbit: calm air, the target at the orbit centre, bank for a
    coordinated turn at the commanded airspeed and radius, level pitch, the
    gimbal on the target (:func:`localization.geometry.look_at_gimbal`).
    """
    from localization.geometry import look_at_gimbal
    from localization.sensitivity import Nominal

    m = scn.mission
    R, V, h = float(m.orbit.radius_m), float(m.airspeed_mps), float(m.altitude_m)
    sign = 1.0 if getattr(m.orbit, "direction", "cw") == "cw" else -1.0
    roll = sign * math.degrees(math.atan(V * V / (9.80665 * R)))
    pitch = 0.0
    att = np.radians([[roll, pitch, 0.0]])
    gim = np.degrees(look_at_gimbal([[0.0, sign * R, 0.0]], [[0.0, 0.0, -h]], att)[0])
    cam = scn.camera
    pick = lambda given, ideal: float(ideal if given is None or not math.isfinite(given) else given)  # noqa: E731 (a local shorthand)
    return Nominal(
        gimbal_az_deg=pick(gimbal_az_deg, gim[0]),
        gimbal_el_deg=pick(gimbal_el_deg, gim[1]),
        roll_deg=pick(roll_deg, roll),
        pitch_deg=pick(pitch_deg, pitch),
        yaw_deg=0.0,
        altitude_m=h,
        pixel_x=cam.width_px / 2,
        pixel_y=cam.height_px / 2,
        focal_px=cam.fx_px,
    )


def predict(scn, nominal=None) -> dict:
    """Gamma (slope, SP) and the Monte Carlo r95 for ``scn``'s error budget at ``nominal``; errors as ``error``."""
    from localization.sensitivity import run_study
    from sim.experiments.study import uncertainty_of

    nominal = nominal or orbit_nominal(scn)
    try:
        st = run_study(nominal, uncertainty_of(scn), samples=MC_SAMPLES, seed=0, n_grid=21)
    except ValueError as exc:
        return {"error": str(exc)}
    return {"gamma_slope_m": st.gamma_slope_m, "gamma_sp_m": st.gamma_sp_m, "mc_r95_m": st.monte_carlo.r95_m, "nominal": nominal}


def _nominal_text(n) -> str:
    return (
        f"gimbal az {n.gimbal_az_deg:.1f} deg, el {n.gimbal_el_deg:.1f} deg, roll {n.roll_deg:.1f} deg, "
        f"pitch {n.pitch_deg:.1f} deg, altitude {n.altitude_m:.0f} m"
    )


# ---------------------------------------------------------------------- run report


def _scene_top_view(ax, scn) -> bool:
    """Draw the scene's terrain colours and objects from above on ``ax`` (no renderer); False if impossible."""
    try:
        from sim.world import build_scene

        scene = build_scene(scn)
    except Exception:
        return False
    from matplotlib.collections import PolyCollection

    T = scene.terrain
    mesh = scene.terrain_mesh(with_skirt=False, texel_m=1.0)
    img = np.asarray(mesh.vertex_rgb, float).reshape(len(T.north_m), len(T.east_m), 3)
    n0, n1, e0, e1 = T.bounds_ne_m
    if scene.layout is not None and mesh.texture_rgb is not None:  # a landscape: its image (1 m texels), shaded
        import cv2

        tex = np.asarray(mesh.texture_rgb, float) / 255.0
        shade = cv2.resize(img[::-1].astype(np.float32), (tex.shape[1], tex.shape[0]), interpolation=cv2.INTER_LINEAR)
        ax.imshow(np.clip(tex * shade, 0, 1), origin="upper", extent=(e0, e1, n0, n1), interpolation="bilinear", zorder=0)
    else:
        ax.imshow(np.clip(img, 0, 1), origin="lower", extent=(e0, e1, n0, n1), interpolation="bilinear", zorder=0)
    meshes = list(scene.object_meshes()) + [scene.target_mesh()]
    for m in meshes:
        p, f = np.asarray(m.positions_ned_m, float), np.asarray(m.faces)
        col = m.face_rgb if m.face_rgb is not None else np.asarray(m.vertex_rgb)[f].mean(axis=1)
        order = np.argsort(p[f][:, :, 2].mean(axis=1))[::-1]  # lowest (largest down) first, tops last
        polys = p[f][order][:, :, [1, 0]]
        ax.add_collection(PolyCollection(polys, facecolors=np.clip(np.asarray(col)[order], 0, 1), edgecolors="none", zorder=1))
    return True


def _flight_figure(d: pd.DataFrame, scn):
    """The UAV's path over the scene with the truth: a moving target's track, its final position starred
    (the orbit circle drawn about it); the axes frame everything drawn."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    tn_all, te_all = d["true_north_m"].to_numpy(float), d["true_east_m"].to_numpy(float)
    tn, te = float(tn_all[-1]), float(te_all[-1])
    moving = bool(np.nanmax(np.hypot(tn_all - tn, te_all - te)) > 0.01)
    drew_scene = scn is not None and _scene_top_view(ax, scn)
    ax.plot(d["east_m"], d["north_m"], ".", ms=1.5, color="navy", label="UAV (telemetry at detections)", zorder=2)
    r = float(scn.mission.orbit.radius_m) if scn is not None else float(np.median(np.hypot(d["north_m"] - tn, d["east_m"] - te)))
    a = np.linspace(0, 2 * np.pi, 200)
    ax.plot(
        te + r * np.sin(a),
        tn + r * np.cos(a),
        "--",
        color="deepskyblue",
        lw=1,
        label=f"orbit radius {r:.0f} m about the {'final ' if moving else ''}target",
        zorder=2,
    )
    if moving:
        ax.plot(te_all, tn_all, "-", color="red", lw=1.2, label="target track (truth)", zorder=3)
    ax.plot(te, tn, marker="*", ms=14, color="red", mec="k", label="target at the end (truth)" if moving else "target (truth)", zorder=3)
    n = np.r_[d["north_m"].to_numpy(float), tn_all, tn - r, tn + r]
    e = np.r_[d["east_m"].to_numpy(float), te_all, te - r, te + r]
    keep = np.isfinite(n) & np.isfinite(e)
    n, e = n[keep], e[keep]
    half = 0.5 * max(n.max() - n.min(), e.max() - e.min()) + 10.0
    cn, ce = 0.5 * (n.max() + n.min()), 0.5 * (e.max() + e.min())
    ax.set_xlim(ce - half, ce + half)
    ax.set_ylim(cn - half, cn + half)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("flight path over the scene (top view)" if drew_scene else "flight path")
    fig.tight_layout()
    return fig, drew_scene


def _gimbal_lambda_figure(d: pd.DataFrame):
    plt = _plt()
    fig, axs = plt.subplots(3, 1, figsize=(7.0, 6.5), sharex=True)
    t = d["t_s"]
    axs[0].plot(t, d["gimbal_az_deg"], lw=0.8)
    axs[0].set_ylabel("gimbal az (deg)")
    axs[1].plot(t, d["gimbal_el_deg"], lw=0.8, color="tab:orange")
    axs[1].set_ylabel("gimbal el (deg)")
    axs[2].plot(t, d["lambda_m"], lw=0.8, color="tab:green")
    axs[2].set_ylabel("lambda (m)")
    axs[2].set_xlabel("time (s)")
    for ax in axs:
        ax.grid(True, alpha=0.3)
    fig.suptitle("gimbal (commanded, as telemetered) and image depth lambda at each detection")
    fig.tight_layout()
    return fig


VIEWER_CAPTION = (
    "The run's recording in the rerun viewer at the end of the flight (uavloc figures, headless): the truth "
    "(red, with its pin) and the estimates over the raw samples, the orbit at altitude and on the ground, "
    "the camera and the plots up to the end."
)


def _viewer_section(folder: Path, take: bool) -> str:
    """The viewer's picture of the run's recording: ``rerun_viewer.png`` when uavloc figures wrote one
    after the recording, else one taken now (headless), else a note saying why there is none."""
    rrd = folder / "recording.rrd"
    if not rrd.is_file():
        return _p("no viewer picture: the run has no recording.rrd (flown with --no-recording)", "note")
    png = folder / "rerun_viewer.png"
    if png.is_file() and png.stat().st_mtime >= rrd.stat().st_mtime:
        return _png(png.read_bytes(), VIEWER_CAPTION + " (rerun_viewer.png)")
    if not take:
        return _p(
            f"no viewer picture: not taken (uavloc report --no-screenshot); uavloc figures --recording {rrd} takes it, "
            f"uavloc view {folder} opens the recording",
            "note",
        )
    import tempfile

    from sim.output.figures import FiguresUnavailable, screenshot_recording

    with tempfile.TemporaryDirectory(prefix="uavloc-report-") as tmp:
        try:
            data = screenshot_recording(rrd, Path(tmp) / "viewer.png").read_bytes()
        except FiguresUnavailable as exc:
            return _p(
                f"no viewer picture: the viewer's headless renderer is not available here ({exc}); open the recording "
                f"with uavloc view {folder}",
                "note",
            )
    return _png(data, VIEWER_CAPTION)


def _run_report(folder: Path, scenario: str | None, screenshot: bool = True) -> _Page:
    from sim.output.plots import convergence_figure, estimates_figure

    metrics = _read_mapping(
        folder / "metrics.json", "a run's metrics.json is written last, when the run ends: fly the run again, or report a finished run"
    )
    d = pd.read_csv(folder / "samples.csv")
    names = list(metrics.get("estimators", metrics.get("filters", {})))
    scn, scn_note = None, None
    yaml_path = folder / SCENARIO_NAME
    if yaml_path.is_file():
        try:
            scn = _load_scenario(yaml_path)
        except Exception as exc:  # an old or hand-edited file: show it, report why it did not load
            scn_note = f"{SCENARIO_NAME} did not load ({type(exc).__name__}: {exc}); figures use samples.csv only"
    elif scenario is not None:
        scn = _load_scenario(scenario, [f"seed={metrics.get('seed', 0)}"])
    page = _Page(f"uavloc run report: {metrics.get('scenario', folder.name)} (seed {metrics.get('seed', '-')})")

    # summary
    raw = metrics.get("raw", {})
    rows = [
        [
            "raw samples: rms / median / p95 (m)",
            f"{_fmt(raw.get('rms_error_m'))} / {_fmt(raw.get('median_error_m'))} / {_fmt(raw.get('p95_error_m'))}",
            "",
            "",
        ]
    ]
    for n in names:
        f = metrics["estimators"][n]
        after = f.get("error_m_after", {})
        rows.append([n, f.get("final_error_m"), after.get("10"), after.get("50")])
    body = _table(["estimate", "final error (m)", "after 10 s", "after 50 s"], rows)
    facts = [
        [k, metrics.get(k)]
        for k in (
            "scenario",
            "seed",
            "sim_time_s",
            "wall_time_s",
            "real_time_factor",
            "frames",
            "detections",
            "samples_used",
            "first_sample_t_s",
            "termination",
        )
    ]
    facts.append(["orbit radius rms error (m)", (metrics.get("orbit") or {}).get("radius_rms_error_m")])
    body += _table(["figure", "value"], facts, left_cols=2)
    page.add("summary", "Summary", body)
    page.add("viewer", "In the viewer", _viewer_section(folder, screenshot))

    # figures
    if len(d):
        body = _figure(
            estimates_figure(d, names, title=metrics.get("scenario", "")),
            "Estimates around the truth (thesis Fig. 5.1/5.3): raw samples used (grey) and not used "
            "(light grey), each estimator's track and final estimate, the 15.5 m circle of ch. 4.",
        )
        body += _figure(
            convergence_figure(d, names, title=metrics.get("scenario", "")),
            "Horizontal error against time since the first detection, per estimator (Fig. 5.4).",
        )
    else:
        body = _p("no detections: samples.csv is empty, nothing to plot", "note")
    page.add("figures", "Estimates and convergence", body)

    # flight path
    if len(d):
        fig, drew = _flight_figure(d, scn)
        cap = (
            "Flight path (telemetry at each detection) over the scene's terrain and objects seen from above, the "
            "target and the orbit radius about it."
            if drew
            else "Flight path (telemetry at each detection), the target and the orbit radius about it "
            "(no scene: " + ("the scenario is not known" if scn is None else "the scene did not load") + ")."
        )
        body = _figure(fig, cap)
    else:
        body = _p("no detections: no telemetry rows to draw", "note")
    page.add("flight", "Flight path", body)

    # gimbal and lambda
    body = (
        _figure(_gimbal_lambda_figure(d), "Gimbal azimuth and elevation and lambda at each detection.")
        if len(d)
        else _p("no detections", "note")
    )
    page.add("gimbal", "Gimbal and lambda", body)

    # prediction
    if scn is not None and len(d):
        used = d[d["used"].astype(bool)]
        med = used[["gimbal_az_deg", "gimbal_el_deg", "roll_deg", "pitch_deg"]].median() if len(used) else {}
        nom = orbit_nominal(
            scn, *(float(med[k]) if len(used) else None for k in ("gimbal_az_deg", "gimbal_el_deg", "roll_deg", "pitch_deg"))
        )
        pr = predict(scn, nom)
        if "error" in pr:
            body = _p(f"no prediction: {pr['error']}", "note")
        else:
            body = _table(
                ["figure", "measured p95 (m)", "Monte Carlo r95 (m)", "Gamma slope (m)", "Gamma SP (m)"],
                [["raw per-sample error", raw.get("p95_error_m"), pr["mc_r95_m"], pr["gamma_slope_m"], pr["gamma_sp_m"]]],
            )
            body += _p(
                "Prediction (uavloc sensitivity) with the scenario's error budget (U = 2 sigma, "
                f"sim.experiments.study.uncertainty_of) at the median flown geometry: {_nominal_text(nom)}."
            )
    else:
        body = _p("no prediction: the scenario is not known (no scenario.yaml) or there were no detections", "note")
    page.add("prediction", "Measured against the chapter-4 prediction", body)

    # events
    ev = metrics.get("events", [])
    body = _table(["t (s)", "event"], [[e.get("t_s"), e.get("text")] for e in ev], left_cols=2) if ev else _p("no events")
    page.add("events", "Events", body)

    # scenario
    if yaml_path.is_file():
        body = (_p(scn_note, "note") if scn_note else "") + f"<pre>{html.escape(yaml_path.read_text())}</pre>"
    elif scn is not None:
        body = (
            _p(
                f"this run folder has no {SCENARIO_NAME}; shown: the scenario given with --scenario, which may differ from what flew",
                "note",
            )
            + f"<pre>{html.escape(scenario_yaml(scn))}</pre>"
        )
    else:
        body = _p(
            f"this run folder has no {SCENARIO_NAME}: the scenario as flown is not recorded "
            f"(scenario {metrics.get('scenario')!r}, seed {metrics.get('seed')})",
            "note",
        )
    page.add("scenario", "Scenario as flown", body)
    return page


# ---------------------------------------------------------------------- sweeps and studies


def _estimator_figures(df: pd.DataFrame) -> list[str]:
    figs = [c for c in ("raw_p95_error_m", "raw_median_error_m") if c in df]
    return figs + [c for c in df.columns if c.endswith("_final_error_m")]


def _label(col: str) -> str:
    return col.replace("_final_error_m", "").replace("_error_m", "")


def _key_figure(df: pd.DataFrame, key: str, figs: list[str], others: list[str]):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.0, 4.5))
    g = df.groupby(key)[figs]
    mean, std, n = g.mean(), g.std(ddof=1), g.count()
    numeric = pd.api.types.is_numeric_dtype(mean.index)
    x = mean.index.to_numpy(float) if numeric else np.arange(len(mean))
    from sim.output.colors import estimator_colors, mpl

    names = [_label(c) for c in figs if c.endswith("_final_error_m")]
    colors = {n: mpl(v) for n, v in estimator_colors(names).items()}  # as the run's plots and recording
    raw_colors = {"raw_p95_error_m": "0.35", "raw_median_error_m": "0.65"}
    for k, c in enumerate(figs):
        ax.errorbar(
            x, mean[c], yerr=std[c].fillna(0.0), marker="o", capsize=3, label=_label(c), color=raw_colors.get(c) or colors[_label(c)]
        )
    if not numeric:
        ax.set_xticks(x, [str(v) for v in mean.index])
    ax.set_xlabel(key)
    ax.set_ylabel("horizontal error (m)")
    spread = "seeds" + (f" and {', '.join(others)}" if others else "")
    ax.set_title(f"error against {key}: mean +- std over {spread} (n = {int(n.min().min())}..{int(n.max().max())})", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _tick(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def heat_figure(df: pd.DataFrame, kx: str, ky: str, metric: str, title: str | None = None):
    """One heat map of ``metric`` over ``kx`` (columns) x ``ky`` (rows): each cell the mean over its
    runs, written ``mean ± sd (n)`` (the seed spread; ``(n)`` alone for one run); a cell with no run blank."""
    plt = _plt()
    g = df.groupby([ky, kx])[metric]
    mean, sd, n = g.mean().unstack(kx), g.std(ddof=1).unstack(kx), g.count().unstack(kx)
    n = n.reindex(index=mean.index, columns=mean.columns)
    sd = sd.reindex(index=mean.index, columns=mean.columns)
    fig, ax = plt.subplots(figsize=(1.6 + 1.45 * mean.shape[1], 1.4 + 0.75 * mean.shape[0]))
    im = ax.imshow(mean.to_numpy(float), origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(mean.shape[1]), [_tick(v) for v in mean.columns], fontsize=8)
    ax.set_yticks(range(mean.shape[0]), [_tick(v) for v in mean.index], fontsize=8)
    vals = mean.to_numpy(float)
    finite = vals[np.isfinite(vals)]
    mid = float(np.median(finite)) if finite.size else 0.0
    for (i, j), v in np.ndenumerate(vals):
        if not math.isfinite(v):
            continue
        k, s_ = int(n.iat[i, j]), float(sd.iat[i, j])
        text = f"{v:.2f}\n± {s_:.2f} ({k})" if k > 1 and math.isfinite(s_) else f"{v:.2f}\n({k})"
        ax.text(j, i, text, ha="center", va="center", fontsize=7, color="k" if v > mid else "w")
    ax.set_xlabel(kx, fontsize=8)
    ax.set_ylabel(ky, fontsize=8)
    ax.set_title(title or f"{_label(metric)} (m): mean ± sd over seeds (runs)", fontsize=9)
    fig.colorbar(im, ax=ax, shrink=0.85)
    fig.tight_layout()
    return fig


@dataclass(frozen=True)
class _SweepMeta:
    """What a sweep folder says of itself: ``name`` (the title), ``scenario`` (a name, a path or the
    manifest's resolved document, for the predictions; None if unknown), ``fixed`` overrides and the
    swept ``keys`` (from the manifest's grid and random samples; None without a manifest)."""

    name: str
    scenario: Any
    fixed: tuple[str, ...]
    keys: Optional[list[str]]


def _sweep_meta(folder: Path, scenario: str | None) -> _SweepMeta:
    """--scenario, else sweep.json (its scenario document, grid and samples), else the folder name."""
    meta = folder / "sweep.json"
    fixed: tuple[str, ...] = ()
    keys: Optional[list[str]] = None
    doc = None
    name = None
    if meta.is_file():
        m = _read_mapping(meta, "a sweep writes it before its first run: rerun the sweep into this folder")
        fixed = tuple(m.get("fixed", ()))
        keys = [k for k, _ in m.get("grid", ())]
        for sample in m.get("samples", ())[:1]:  # random (Latin hypercube) points: their keys
            keys += [k for k, _ in sample if k not in keys]
        doc = m.get("scenario")
        if isinstance(doc, dict):  # the resolved document (manifest format 1)
            src = m.get("scenario_source")
            name = str(doc.get("name") or (Path(src).stem if src else folder.name))
        elif isinstance(doc, str):
            name = Path(doc).stem
    if scenario is not None:
        return _SweepMeta(Path(scenario).stem, scenario, fixed, keys)
    if doc is not None:
        return _SweepMeta(name, doc, fixed, keys)
    parts = folder.name.split("-")  # default folder names: sweep-<scenario>-<date>-<time> (older: <scenario>-<date>-<time>)
    stem = parts[1] if parts[0] == "sweep" and len(parts) > 1 else parts[0]
    from sim.config.scenario import resolve_scenario_path

    try:
        known = resolve_scenario_path(stem).is_file()
    except Exception:  # noqa: BLE001 (no such scenario: the report says the prediction needs --scenario)
        known = False
    return _SweepMeta(stem if known else folder.name, stem if known else None, fixed, keys)


def _ok_runs(df: pd.DataFrame) -> pd.DataFrame:
    """The runs whose figures are results (sim.experiments.sweep.run_status ``ok``): runs that raised and
    flights that left the envelope are left out of every statistic, as in every experiment."""
    if "termination" not in df:
        return df
    from sim.experiments.sweep import run_status

    return df[df["termination"].map(run_status) == "ok"]


def _prediction_section(df: pd.DataFrame, keys: list[str], scenario, fixed: tuple[str, ...]) -> tuple[str, dict]:
    """The section's HTML and, per grid point (the tuple of its key values), the predicted r95 (m)."""
    if scenario is None:
        return _p("no prediction: the scenario is not known (pass --scenario to uavloc report)", "note"), {}
    rows, meas, pred, failures, by_point = [], [], [], [], {}
    ok = _ok_runs(df)
    groups = df.groupby(keys) if keys else [((), df)]
    for vals, g in groups:
        vals = vals if isinstance(vals, tuple) else (vals,)
        ov = list(fixed) + [f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in zip(keys, vals)]
        try:
            scn = _load_scenario(scenario, ov)
            pr = predict(scn)
        except Exception as exc:
            pr = {"error": f"{type(exc).__name__}: {exc}"}
        g_ok = ok.loc[ok.index.intersection(g.index)]
        p95 = g_ok["raw_p95_error_m"].astype(float) if "raw_p95_error_m" in g_ok else pd.Series(dtype=float)
        m, s = float(p95.mean()), float(p95.std(ddof=1)) if p95.count() > 1 else float("nan")
        if "error" in pr:
            rows.append([*vals, m, s, "no prediction (below)", None, None, None])
            failures.append(f"{', '.join(ov) or 'the scenario'}: {pr['error']}")
        else:
            ratio = m / pr["mc_r95_m"] if pr["mc_r95_m"] and math.isfinite(m) else float("nan")
            rows.append([*vals, m, s, pr["mc_r95_m"], ratio, pr["gamma_slope_m"], pr["gamma_sp_m"]])
            meas.append(m)
            pred.append(pr["mc_r95_m"])
            by_point[tuple(vals)] = pr["mc_r95_m"]
    body = _table(
        [
            *keys,
            "measured raw p95 (m), mean",
            "std over seeds",
            "predicted Monte Carlo r95 (m)",
            "measured / predicted",
            "Gamma slope (m)",
            "Gamma SP (m)",
        ],
        rows,
        left_cols=len(keys),
    )
    if failures:  # never an empty cell without its reason
        body += _p(
            f"{len(failures)} of {len(rows)} grid points have no prediction: "
            + "; ".join(html.escape(f) for f in failures[:5])
            + (" ..." if len(failures) > 5 else ""),
            "note",
        )
    if pred:
        plt = _plt()
        fig, ax = plt.subplots(figsize=(5.0, 4.5))
        ax.plot(pred, meas, "o")
        hi = max(max(pred), np.nanmax(meas) if np.isfinite(meas).any() else 0) * 1.1 + 1
        ax.plot([0, hi], [0, hi], "k--", lw=0.8, label="measured = predicted")
        ax.set_xlabel("Monte Carlo r95 (m), predicted")
        ax.set_ylabel("raw p95 (m), measured (mean over seeds)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        body += _figure(fig, "Measured raw p95 against the predicted 95 % radius, one point per grid point.")
    body += _p(
        f"Prediction (uavloc sensitivity, {MC_SAMPLES} Monte Carlo draws) for scenario {_scenario_name(scenario)!r} with "
        "each grid point's error budget (sim.experiments.study.uncertainty_of) at the ideal orbit geometry (calm "
        "air, coordinated bank, level pitch, gimbal on the target); it covers the raw per-sample error only. "
        "The measured figure is over the runs whose flight held (failed runs and flights that left the envelope "
        "are left out)." + (f" Fixed overrides: {', '.join(fixed)}." if fixed else "")
    )
    return body, by_point


def _scenario_name(scenario) -> str:
    if isinstance(scenario, dict):
        return str(scenario.get("name") or "the sweep's scenario")
    return str(scenario)


def _failed_section(df: pd.DataFrame, keys: list[str]) -> str:
    """Every run that raised or whose flight left the envelope, with its reason (its termination)."""
    if "termination" not in df:
        return _p("the results have no termination column: failed runs cannot be told apart", "note")
    from sim.experiments.sweep import run_status

    status = df["termination"].map(run_status)
    bad = df[status != "ok"]
    if not len(bad):
        return _p(f"none: every one of the {len(df)} runs flew its whole flight and gave figures")
    what = {"error": "the run raised (no figures)", "flight_failed": "the flight left the envelope (figures left out)"}
    rows = [
        [int(r["index"]) if "index" in r else "-", *[r[k] for k in keys], r.get("seed", "-"), what[status[i]], str(r["termination"])]
        for i, r in bad.iterrows()
    ]
    n_err, n_ff = int((status == "error").sum()), int((status == "flight_failed").sum())
    body = _p(
        f"{n_err} run(s) raised and {n_ff} flight(s) left the envelope, of {len(df)}; all are left out of the "
        "statistics above (the summary, the figures, the heat maps and the measured side of the prediction)."
        + (" Rerunning the same sweep command with --out this folder flies the runs that raised again." if n_err else "")
    )
    return body + _table(["index", *keys, "seed", "what", "reason (termination)"], rows, left_cols=0)


def _sweep_report(folder: Path, scenario: str | None) -> _Page:
    if (folder / "results.parquet").is_file() and (
        not (folder / "results.csv").is_file() or (folder / "results.parquet").stat().st_mtime >= (folder / "results.csv").stat().st_mtime
    ):
        df = pd.read_parquet(folder / "results.parquet")
    else:
        df = pd.read_csv(folder / "results.csv")
    df = df.sort_values("index").reset_index(drop=True) if "index" in df else df
    meta = _sweep_meta(folder, scenario)
    if meta.keys is not None:  # the manifest names what was swept
        keys = [k for k in meta.keys if k in df.columns]
    else:  # an old folder: every column that is no result
        keys = [c for c in df.columns if c not in _SWEEP_FIXED and not c.endswith("_error_m")]
    ok = _ok_runs(df)
    figs = [c for c in _estimator_figures(df) if ok[c].notna().any()] if len(ok) else []
    scenario, fixed = meta.scenario, meta.fixed
    page = _Page(f"uavloc sweep report: {meta.name}")
    from sim.experiments.sweep import run_status

    status = df["termination"].map(run_status) if "termination" in df else pd.Series("ok", index=df.index)
    total = _sweep_total(folder)
    finished = max(len(df), _log_lines(folder / "runs.jsonl"))
    body = ""
    if total is not None and finished < total:  # a stopped sweep: its manifest plans more than ran
        lag = (
            f" (results.csv holds {len(df)} of them: it is rewritten every {RESULTS_EVERY_S:g} s while a sweep runs)"
            if len(df) < finished
            else ""
        )
        body += _p(
            f"Incomplete: {finished} of the {total} runs this sweep plans (its grid points x seeds, sweep.json) ran "
            f"(runs.jsonl){lag}; everything below is over those. Rerun the same uavloc sweep command with --out "
            f"{folder} to finish it.",
            "note",
        )
    body += _p(
        f"{len(df)} runs{f' of {total}' if total is not None else ''}, swept keys: {', '.join(keys) or '(none)'}, seeds: "
        f"{df['seed'].nunique() if 'seed' in df else '-'}, failed runs: {int((status == 'error').sum())}, flights that "
        f"left the envelope: {int((status == 'flight_failed').sum())} (both listed below and left out of the statistics)"
    )
    if (folder / "summary.csv").is_file():
        body += "<h3>Summary (mean over seeds)</h3>" + _df_table(pd.read_csv(folder / "summary.csv"), left_cols=max(1, len(keys)))
    else:
        body += _p("no summary.csv (a sweep writes it when it ends or is stopped)", "note")
    body += "<h3>All runs</h3>" + _df_table(df, left_cols=0)
    page.add("results", "Results", body)

    page.add("failed", "Failed runs and flights that left the envelope", _failed_section(df, keys))

    if keys and figs:
        body = "".join(
            _figure(
                _key_figure(ok, k, figs, [o for o in keys if o != k]),
                f"Error against {k}, per estimator: mean +- std over seeds (runs that held their flight).",
            )
            for k in keys
        )
    else:
        body = _p(
            "no figures: " + ("nothing swept (no grid keys)" if not keys else "no run gave error figures (see the failed runs)"), "note"
        )
    page.add("by-key", "Error against each swept key", body)

    pred_body, predicted = _prediction_section(df, keys, scenario, fixed)
    many = [k for k in keys[:2] if ok[k].nunique() > HEAT_MAX_VALUES] if len(keys) >= 2 else []
    if len(keys) >= 2 and figs and not many:
        kx, ky = keys[0], keys[1]
        others = keys[2:]
        body = _p(
            f"One map per figure over the two main keys, {kx} (across) and {ky} (up); each cell: the mean over "
            "its seeds ± their standard deviation (the number of runs)"
            + (f", pooled over {', '.join(others)}" if others else "")
            + "; failed runs and flights that left the envelope left out."
        )
        body += "".join(_figure(heat_figure(ok, kx, ky, c), f"{_label(c)} over {kx} x {ky}.") for c in figs)
        if predicted and "raw_p95_error_m" in ok and not others:
            pr = ok[[kx, ky, "raw_p95_error_m"]].copy()
            pr["measured_over_predicted"] = [
                r["raw_p95_error_m"] / predicted[(r[kx], r[ky])] if (r[kx], r[ky]) in predicted else np.nan for _, r in pr.iterrows()
            ]
            if pr["measured_over_predicted"].notna().any():
                body += _figure(
                    heat_figure(pr, kx, ky, "measured_over_predicted", "raw p95 measured / predicted Monte Carlo r95: mean ± sd (runs)"),
                    f"The measured raw p95 over the chapter-4 prediction, over {kx} x {ky} (1: as predicted).",
                )
    elif many:
        body = _p(
            f"no heat maps: {', '.join(many)} take(s) more than {HEAT_MAX_VALUES} values (random samples); the error "
            "against each swept key above shows them",
            "note",
        )
    else:
        body = _p(
            "no heat maps: they need two swept keys" + (f" (this sweep has {len(keys)})" if len(keys) < 2 else " and error figures"), "note"
        )
    page.add("heatmaps", "Heat maps", body)

    page.add("prediction", "Measured against the chapter-4 prediction", pred_body)
    return page


def _study_report(folder: Path, scenario: str | None) -> _Page:
    meta = (
        _read_mapping(folder / "study.json", "uavloc study --out writes it at the end: run the study again")
        if (folder / "study.json").is_file()
        else None
    )
    runs = pd.read_csv(folder / "runs.csv") if (folder / "runs.csv").is_file() else pd.DataFrame()
    name = scenario
    if name is None and (folder / STUDY_MANIFEST).is_file():  # the scenario it flew, from its manifest
        try:
            doc = json.loads((folder / STUDY_MANIFEST).read_text()).get("scenario")
            name = doc.get("name") if isinstance(doc, dict) else doc
        except (OSError, ValueError, AttributeError):
            name = None
    page = _Page(f"uavloc study report: {name or folder.name}")
    seeds_flown = runs["seed"].nunique() if "seed" in runs else None
    if meta:
        asked = meta["seeds"]
        flown = f"{seeds_flown} of {asked} seeds" if seeds_flown is not None and seeds_flown != asked else f"{asked} seeds"
        body = _p(f"{len(runs)} runs, {flown}, crosswind rejection +-{meta['reject_crosswind_deg']:g} deg")
        fig = meta.get("runs_in_figures")
        if meta.get("interrupted"):
            over = f" The figures are over {fig['without']} runs without and {fig['with']} with the rejection." if fig else ""
            body += _p(
                f"The study was interrupted after {meta.get('runs_finished', len(runs))} finished runs of {2 * asked}.{over}", "note"
            )
    else:
        body = _p(f"{len(runs)} runs" + (f", {seeds_flown} seeds" if seeds_flown is not None else ""))
    body += _df_table(runs, left_cols=0) if len(runs) else _p("no runs.csv", "note")
    page.add("results", "Results", body)

    if meta:
        rows = []
        for name, f in meta.get("estimators", {}).items():
            th, wo, wi = f.get("thesis", [None, None]), f.get("without", [None, None]), f.get("with", [None, None])
            rows.append([name, th[0], f"{_fmt(wo[0])} +- {_fmt(wo[1])}", th[1], f"{_fmt(wi[0])} +- {_fmt(wi[1])}"])
        body = _table(
            [
                "estimator",
                "thesis, no wind corr.",
                "ours, no rejection (mean +- sd)",
                "thesis, wind corr.",
                f"ours, reject +-{meta.get('reject_crosswind_deg', 0):g} deg crosswind",
            ],
            rows,
        )
        body += _p("Final filter error (m) over seeds beside the thesis's Table 5.1.")
    else:
        body = _p("no study.json: the Table 5.1 counterpart is not available", "note")
    page.add("table51", "Table 5.1 counterpart", body)

    if len(runs):
        df = runs.copy()
        key = "reject_crosswind_deg"
        if key in df:
            df[key] = df[key].map(lambda v: "none" if v is None or (isinstance(v, float) and math.isnan(v)) else f"+-{float(v):g} deg")
        figs = [c for c in _estimator_figures(df) if df[c].notna().any()]
        body = (
            _figure(_key_figure(df, key, figs, []), "Error without and with the crosswind rejection: mean +- std over seeds.")
            if key in df and figs
            else _p("no per-run figures", "note")
        )
    else:
        body = _p("no runs.csv", "note")
    page.add("by-key", "Error against the crosswind rejection", body)

    if meta:
        n = meta.get("mc_nominal", {})
        raw = meta.get("raw_p95_m", {})
        body = _table(
            ["figure", "value (m)"],
            [
                ["pooled raw p95, no rejection", raw.get("without")],
                ["pooled raw p95, with rejection", raw.get("with")],
                ["Monte Carlo r95 at the flown geometry", meta.get("mc_r95_m")],
                ["p95 / r95", meta.get("p95_over_r95")],
            ],
            left_cols=1,
        )
        if n:
            body += _p(
                "Flown geometry (median of the pooled samples): "
                + ", ".join(f"{k} {float(v):.1f}" for k, v in n.items() if isinstance(v, (int, float)))
            )
    else:
        body = _p("no study.json", "note")
    page.add("prediction", "Measured against the chapter-4 prediction", body)
    return page


# ---------------------------------------------------------------------- compare, budget, snapshot


def _runs_section(folder: Path, what: str) -> str:
    if not (folder / "runs.csv").is_file():
        return _p(f"no runs.csv: the {what}'s runs are not listed", "note")
    runs = pd.read_csv(folder / "runs.csv")
    return _p(f"{len(runs)} runs (runs.csv)") + (_df_table(runs, left_cols=0) if len(runs) else _p("runs.csv holds no run", "note"))


def _markdown_table(md: str) -> str:
    """The pipe tables of a Markdown text as HTML tables, its other lines as paragraphs."""
    out, lines, i = [], md.splitlines(), 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("|") and i + 1 < len(lines) and set(lines[i + 1].replace("|", "").strip()) <= {"-", ":"}:
            head = [c.strip() for c in line.strip().strip("|").split("|")]
            i += 2
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                rows.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            out.append(_table(head, rows))
            continue
        text = line.lstrip("#").strip()
        if text:
            out.append(f"<h3>{html.escape(text)}</h3>" if line.startswith("#") else _p(text))
        i += 1
    return "".join(out)


def _compare_report(folder: Path, scenario: str | None) -> _Page:
    cells = pd.read_csv(folder / "comparison.csv")
    page = _Page(f"uavloc compare report: {folder.name}")
    md = folder / "comparison.md"
    body = _markdown_table(md.read_text()) if md.is_file() else _p("no comparison.md: the table below is comparison.csv's", "note")
    page.add("table", "Final error per scenario and method", body)

    flown = cells[cells["available"].astype(bool) & (cells["runs"] > 0)] if "available" in cells else cells
    if len(flown):
        from sim.output.colors import estimator_colors, mpl

        plt = _plt()
        rows_ = list(dict.fromkeys(flown["row"]))
        methods = list(dict.fromkeys(flown["method"]))
        colors = {m: mpl(c) for m, c in estimator_colors(methods).items()}
        fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(rows_) * max(1, len(methods)) / 2), 4.5))
        w = 0.8 / max(1, len(methods))
        for k, m in enumerate(methods):
            sub = flown[flown["method"] == m].set_index("row").reindex(rows_)
            x = np.arange(len(rows_)) + (k - (len(methods) - 1) / 2) * w
            med = sub["median_final_error_m"].to_numpy(float)
            lo = med - sub["median_ci95_low_m"].to_numpy(float)
            hi = sub["median_ci95_high_m"].to_numpy(float) - med
            yerr = np.nan_to_num(np.vstack([lo, hi]), nan=0.0)
            ax.bar(x, med, w, yerr=yerr, capsize=2, label=m, color=colors[m])
        ax.set_xticks(np.arange(len(rows_)), rows_, rotation=20, fontsize=8)
        ax.set_ylabel("final error (m): median, 95 % bootstrap interval")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        body = _figure(fig, "Median final error per scenario row and method, with its 95 % bootstrap interval.")
    else:
        body = _p("no figure: no cell was flown (every method n/a, or every run failed; see the notes below)", "note")
    note = cells["note"].map(lambda v: "" if pd.isna(v) else str(v)) if "note" in cells else pd.Series("", index=cells.index)
    notes = cells[note != ""]
    if len(notes):
        body += "<h3>Notes</h3>" + _table(["row", "method", "note"], notes[["row", "method", "note"]].values.tolist(), left_cols=3)
    page.add("figure", "Median final error", body)
    page.add("cells", "All cells (comparison.csv)", _df_table(cells, left_cols=3))
    page.add("runs", "Runs", _runs_section(folder, "comparison"))
    return page


def _budget_report(folder: Path, scenario: str | None) -> _Page:
    page = _Page(f"uavloc budget report: {folder.name}")
    md = folder / "budget.md"
    body = _markdown_table(md.read_text()) if md.is_file() else _df_table(pd.read_csv(folder / "budget.csv"))
    if not md.is_file():
        body = _p("no budget.md: budget.csv's figures", "note") + body
    page.add("table", "Error budget", body)
    png = folder / "budget.png"
    page.add(
        "figure",
        "Each source's share",
        _png(png.read_bytes(), "budget.png: final error with each source alone and with all but it.")
        if png.is_file()
        else _p("no budget.png in the folder", "note"),
    )
    page.add("runs", "Runs", _runs_section(folder, "budget"))
    return page


def _snapshot_report(folder: Path, scenario: str | None) -> _Page:
    page = _Page(f"uavloc snapshot report: {folder.name}")
    page.add("camera", "Camera view", _png((folder / "camera.png").read_bytes(), "camera.png: the scene as the camera renders it."))
    top = "top.png: the scene from above, with the UAV, its view and the target."
    page.add("top", "Top view", _png((folder / "top.png").read_bytes(), top))
    return page
