"""Run plots in the style of the thesis's Figures 5.1-5.4 (matplotlib, written as PNG).

``estimates.png``: raw estimates, each filter's track and final estimate, the
truth and the chapter-4 accuracy circle, in north/east metres (Fig. 5.1/5.3).
``convergence.png``: each filter's error against time since the first
sample (Fig. 5.4).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

_COLORS = {"true_average": "tab:blue", "moving_average": "tab:orange", "rls": "tab:green", "kalman": "tab:purple"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_run(samples: pd.DataFrame, filter_names: list[str], out_dir: Path, title: str = "",
             accuracy_m: float | None = 15.5) -> list[Path]:
    """Write estimates.png and convergence.png into ``out_dir``; returns the paths (none without samples)."""
    if samples.empty:
        return []
    plt = _plt()
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, make in (("estimates.png", estimates_figure), ("convergence.png", convergence_figure)):
        fig = make(samples, filter_names, title=title, accuracy_m=accuracy_m)
        paths.append(out_dir / name)
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    return paths


def estimates_figure(samples: pd.DataFrame, filter_names: list[str], title: str = "", accuracy_m: float | None = 15.5):
    """Fig. 5.1/5.3: raw estimates, each filter's track, the truth and the accuracy circle (a matplotlib Figure)."""
    plt = _plt()
    d = samples
    used = d[d["used"].astype(bool)]
    tn, te = float(d["true_north_m"].iloc[0]), float(d["true_east_m"].iloc[0])
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    ax.scatter(used["est_east_m"], used["est_north_m"], s=4, c="0.6", label="raw estimates (used)", zorder=1)
    dropped = d[~d["used"].astype(bool)]
    if len(dropped):
        ax.scatter(dropped["est_east_m"], dropped["est_north_m"], s=4, c="0.85", label="raw (not used)", zorder=0)
    for name in filter_names:
        c = _COLORS.get(name)
        ax.plot(d[f"{name}_east_m"], d[f"{name}_north_m"], lw=1.0, color=c, label=f"{name}", zorder=2)
        last = d[[f"{name}_east_m", f"{name}_north_m"]].dropna().tail(1)
        if len(last):
            ax.plot(*last.to_numpy()[0], marker="o", ms=6, color=c, zorder=3)
    ax.plot(te, tn, marker="*", ms=16, color="red", mec="k", label="target (truth)", zorder=4)
    if accuracy_m:
        a = np.linspace(0, 2 * np.pi, 200)
        ax.plot(te + accuracy_m * np.sin(a), tn + accuracy_m * np.cos(a), "k--", lw=0.8,
                label=f"{accuracy_m:g} m (thesis ch. 4)")
    span = max(25.0, float(np.nanpercentile(np.hypot(used["est_north_m"] - tn, used["est_east_m"] - te), 98)) + 5)
    ax.set_xlim(te - span, te + span)
    ax.set_ylim(tn - span, tn + span)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{title} localization results" if title else "localization results")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


def convergence_figure(samples: pd.DataFrame, filter_names: list[str], title: str = "", accuracy_m=None):
    """Fig. 5.4: each filter's error against time since the first sample (a matplotlib Figure)."""
    plt = _plt()
    d = samples
    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    t = d["t_s"] - d["t_s"].iloc[0]
    ax.plot(t, d["err_m"], ".", ms=2, color="0.7", label="raw")
    for name in filter_names:
        ax.plot(t, d[f"{name}_err_m"], lw=1.2, color=_COLORS.get(name), label=name)
    ax.set_xlabel("time since first detection (s)")
    ax.set_ylabel("horizontal error (m)")
    ax.set_ylim(0, max(5.0, float(np.nanpercentile(d["err_m"], 95)) * 1.1))
    ax.set_title(f"{title} filter error convergence" if title else "filter error convergence")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=5, loc="upper right")
    fig.tight_layout()
    return fig
