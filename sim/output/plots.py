"""Run plots in the style of the thesis's Figures 5.1-5.4 (matplotlib, written as PNG).

``estimates.png``: raw estimates, each filter's track and final estimate, the
truth and the chapter-4 accuracy circle, in north/east metres (Fig. 5.1/5.3).
``convergence.png``: each filter's error against time since the first
sample (Fig. 5.4).
"""

from __future__ import annotations

from pathlib import Path

from collections.abc import Mapping, Sequence

import numpy as np

from sim.output.colors import estimator_colors, mpl


def _colors(names: Sequence[str]) -> dict[str, tuple[float, float, float]]:
    return {n: mpl(c) for n, c in estimator_colors(names).items()}


def _same_track(d: Mapping, names: Sequence[str]) -> dict[str, str]:
    """name -> an earlier estimator whose north/east track it equals to 1e-6 m at every sample (e.g. the
    thesis's RLS and the true average, equal by construction): drawn dashed, said in the legend."""
    out = {}
    for i, n in enumerate(names):
        a = np.c_[np.asarray(d[f"{n}_north_m"], float), np.asarray(d[f"{n}_east_m"], float)]
        if not np.isfinite(a).any():
            continue
        for m in names[:i]:
            if m in out:
                continue
            b = np.c_[np.asarray(d[f"{m}_north_m"], float), np.asarray(d[f"{m}_east_m"], float)]
            if np.array_equal(np.isnan(a), np.isnan(b)) and np.nanmax(np.abs(a - b)) <= 1e-6:
                out[n] = m
                break
    return out


def columns_from_rows(rows: Sequence[Mapping], names: Sequence[str]) -> dict[str, np.ndarray]:
    """samples.csv rows (dicts) as columns: bool for an all-bool column, else float64 with NaN for
    missing cells (what pandas makes of them), without importing pandas."""
    out = {}
    for c in names:
        vals = [r.get(c) for r in rows]
        if vals and all(isinstance(v, (bool, np.bool_)) for v in vals):
            out[c] = np.array(vals, bool)
        else:
            out[c] = np.array([np.nan if v is None else v for v in vals], float)
    return out


def _columns(samples) -> Mapping:
    """A DataFrame or a mapping of columns, read as numpy arrays (``d[c]`` -> ndarray)."""
    if isinstance(samples, Mapping):
        return samples
    return {c: samples[c].to_numpy() for c in samples.columns}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_run(samples, filter_names: list[str], out_dir: Path, title: str = "", accuracy_m: float | None = 15.5) -> list[Path]:
    """Write estimates.png and convergence.png into ``out_dir``; returns the paths (none without samples).
    ``samples``: samples.csv as a pandas DataFrame or a mapping of column name -> (N,) array."""
    samples = _columns(samples)
    if not len(samples.get("t_s", ())):
        return []
    out_dir.mkdir(parents=True, exist_ok=True)
    return [plot_one(name, samples, filter_names, out_dir, title, accuracy_m) for name in PLOTS]


def plot_one(name: str, samples, filter_names: list[str], out_dir: Path, title: str = "", accuracy_m: float | None = 15.5) -> Path:
    """Write one of :data:`PLOTS` (``name``) into ``out_dir`` (which exists), as :func:`plot_run` does."""
    plt = _plt()
    fig = PLOTS[name](_columns(samples), filter_names, title=title, accuracy_m=accuracy_m)
    path = out_dir / name
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def estimates_figure(samples, filter_names: list[str], title: str = "", accuracy_m: float | None = 15.5):
    """Fig. 5.1/5.3: raw estimates, each filter's track, the truth and the accuracy circle (a matplotlib Figure).

    A moving target's truth is drawn as its track (the truth at each sample) with its final position
    starred and the accuracy circle there, where the filters' final estimates are compared; the axes
    frame everything drawn."""
    plt = _plt()
    d = _columns(samples)
    used_mask = np.asarray(d["used"]).astype(bool)
    en, ee = np.asarray(d["est_north_m"], float), np.asarray(d["est_east_m"], float)
    tn_all, te_all = np.asarray(d["true_north_m"], float), np.asarray(d["true_east_m"], float)
    tn, te = float(tn_all[-1]), float(te_all[-1])  # the final truth (a stationary target: its one position)
    moving = bool(np.nanmax(np.hypot(tn_all - tn, te_all - te)) > 0.01)
    colors = _colors(filter_names)
    same = _same_track(d, filter_names)
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    ax.scatter(ee[used_mask], en[used_mask], s=4, c="0.6", label="raw estimates (used)", zorder=1)
    if (~used_mask).any():
        ax.scatter(ee[~used_mask], en[~used_mask], s=4, c="0.85", label="raw (not used)", zorder=0)
    drawn_n, drawn_e = [np.array([tn]), tn_all], [np.array([te]), te_all]
    for name in filter_names:
        c = colors[name]
        fe, fn = np.asarray(d[f"{name}_east_m"], float), np.asarray(d[f"{name}_north_m"], float)
        twin = same.get(name)
        ax.plot(
            fe,
            fn,
            lw=1.6 if twin else 1.0,
            ls="--" if twin else "-",
            color=c,
            zorder=2,
            label=f"{name} (= {twin}, drawn dashed)" if twin else name,
        )
        have = np.nonzero(~np.isnan(fe) & ~np.isnan(fn))[0]
        if len(have):
            ax.plot(fe[have[-1]], fn[have[-1]], marker="o", ms=6, color=c, zorder=3)
            drawn_n.append(fn[have]), drawn_e.append(fe[have])
    if moving:
        ax.plot(te_all, tn_all, "-", color="red", lw=1.2, zorder=3.5, label="target track (truth)")
    ax.plot(te, tn, marker="*", ms=16, color="red", mec="k", label="target at the end (truth)" if moving else "target (truth)", zorder=4)
    if accuracy_m:
        a = np.linspace(0, 2 * np.pi, 200)
        ax.plot(te + accuracy_m * np.sin(a), tn + accuracy_m * np.cos(a), "k--", lw=0.8, label=f"{accuracy_m:g} m (thesis ch. 4)")
    # frame: the truth, the filters' tracks, the accuracy circle and 98 % of the used raw points
    n_all, e_all = np.concatenate(drawn_n), np.concatenate(drawn_e)
    keep = np.isfinite(n_all) & np.isfinite(e_all)
    n_all, e_all = n_all[keep], e_all[keep]
    if used_mask.any():
        r = np.hypot(en[used_mask] - tn, ee[used_mask] - te)
        near = r <= np.nanpercentile(r, 98)
        n_all = np.r_[n_all, en[used_mask][near]]
        e_all = np.r_[e_all, ee[used_mask][near]]
    pad = (accuracy_m or 0.0) + 5.0
    lo_n, hi_n = min(n_all.min(), tn - pad), max(n_all.max(), tn + pad)
    lo_e, hi_e = min(e_all.min(), te - pad), max(e_all.max(), te + pad)
    half = max(25.0, 0.5 * max(hi_n - lo_n, hi_e - lo_e) + 5.0)
    cn, ce = 0.5 * (lo_n + hi_n), 0.5 * (lo_e + hi_e)
    ax.set_xlim(ce - half, ce + half)
    ax.set_ylim(cn - half, cn + half)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{title} localization results" if title else "localization results")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


def convergence_figure(samples, filter_names: list[str], title: str = "", accuracy_m=None):
    """Fig. 5.4: each filter's error against time since the first sample (a matplotlib Figure)."""
    plt = _plt()
    d = _columns(samples)
    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    t_s = np.asarray(d["t_s"], float)
    t = t_s - t_s[0]
    err = np.asarray(d["err_m"], float)
    ax.plot(t, err, ".", ms=2, color="0.7", label="raw")
    colors = _colors(filter_names)
    same = _same_track(d, filter_names)
    for name in filter_names:
        twin = same.get(name)
        ax.plot(
            t,
            np.asarray(d[f"{name}_err_m"], float),
            lw=1.6 if twin else 1.2,
            ls="--" if twin else "-",
            color=colors[name],
            label=f"{name} (= {twin})" if twin else name,
        )
    ax.set_xlabel("time since first detection (s)")
    ax.set_ylabel("horizontal error (m)")
    ax.set_ylim(0, max(5.0, float(np.nanpercentile(err, 95)) * 1.1))
    ax.set_title(f"{title} filter error convergence" if title else "filter error convergence")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=5, loc="upper right")
    fig.tight_layout()
    return fig


PLOTS = {"estimates.png": estimates_figure, "convergence.png": convergence_figure}  # a run's plots: file -> figure
