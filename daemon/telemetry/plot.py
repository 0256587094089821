"""Figures from a telemetry log (daemon/telemetry/writer.py's columns): Figure 6's views
(paths, errors, virtual model), setpoints against track speeds and the loop's timing; and the
drawing helpers the simulator's figures share."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

MODEL_STYLES = (("x", "C0"), ("y", "C1"), ("tread", "C2"))  # x_ō, y_ō, T̄
MAX_LINE_POINTS = 20_000  # longer series are drawn decimated (a 1 h log at 1 kHz is 3.6 M)


def path_axes(ax: Axes, title: str) -> None:
    ax.set(title=title, xlabel="x [m]", ylabel="y [m]")
    ax.set_aspect("equal", adjustable="datalim")


def timing_histogram(ax: Axes, counts: Sequence[int], label: str) -> None:
    """Counts in 1 µs bins, drawn up to the last bin used, on a log scale."""
    counts = np.asarray(counts)
    used = np.flatnonzero(counts)
    top = min(int(used.max()) + 2 if used.size else 10, len(counts))
    ax.stairs(counts[:top], np.arange(top + 1), fill=True, alpha=0.6, label=label)
    ax.set_yscale("log")


def finish(fig: Figure, axes: Sequence[Axes], legend: Sequence[Axes]) -> None:
    """Grids on `axes`; a legend on each of `legend` that has a labelled line (a panel can be
    empty for a run, e.g. the terrain-change panel on uniform ground: matplotlib would warn)."""
    for ax in axes:
        ax.grid(True, alpha=0.3)
    for ax in legend:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()


def write_png(fig: Figure, path: Path) -> None:
    fig.savefig(path, dpi=110)
    plt.close(fig)


def draw_telemetry(columns: dict[str, np.ndarray], title: str) -> Figure:
    """Figure 6's views from a telemetry log (daemon/telemetry/writer.py's columns): desired and
    estimated paths, errors, virtual model, setpoints vs. track speeds; and loop timing."""
    t = columns["t_s"] - columns["t_s"][0]
    step = max(1, len(t) // MAX_LINE_POINTS)
    c = {k: v[::step] for k, v in columns.items()}
    tl = t[::step]
    fig, axes = plt.subplots(2, 3, figsize=(17, 9))
    (ax_path, ax_err, ax_model), (ax_speed, ax_time, ax_hist) = axes
    ax_path.plot(c["x_desired_m"], c["y_desired_m"], "k--", lw=1.5, label="desired")
    ax_path.plot(c["x_m"], c["y_m"], lw=1.2, label="estimated")
    path_axes(ax_path, f"{title}: paths")
    ax_err.plot(tl, c["error_m"], lw=1.2, label="|p_od − p̂|")
    ax_err.plot(tl, c["error_x_m"], lw=0.8, label="e_x (along)")
    ax_err.plot(tl, c["error_y_m"], lw=0.8, label="e_y (lateral)")
    ax_err.set(title="position and heading error", xlabel="t [s]", ylabel="[m]")
    ax_heading = ax_err.twinx()
    ax_heading.plot(tl, np.degrees(c["error_theta_rad"]), "C3", lw=0.8, label="e_θ [°]")
    ax_heading.set_ylabel("heading error [°]")
    ax_heading.legend(fontsize=8, loc="lower right")
    for name, style in MODEL_STYLES:
        ax_model.plot(tl, c[f"model_{name}_m"], style, lw=1.2, label=name)
    ax_model.set(title="virtual model: x_ō, y_ō, T̄", xlabel="t [s]", ylabel="[m]")
    for side, style in (("right", "C0"), ("left", "C1")):
        ax_speed.plot(tl, c[f"setpoint_{side}_mps"], style, lw=1.2, label=f"{side} setpoint")
        ax_speed.plot(tl, c[f"track_{side}_mps"], style, lw=0.6, ls=":", label=f"{side} track")
    ax_speed.set(title="crawler speeds", xlabel="t [s]", ylabel="[m/s]")
    ax_time.plot(tl, c["lateness_us"], lw=0.6, label="lateness")
    ax_time.plot(tl, c["compute_us"], lw=0.6, label="compute")
    ax_time.set(title="loop timing", xlabel="t [s]", ylabel="[µs]", yscale="log")
    top = max(np.nanmax(columns["lateness_us"]), np.nanmax(columns["compute_us"]), 10.0)
    bins = np.geomspace(1.0, top * 1.01, 100)
    for key in ("lateness_us", "compute_us"):
        v = columns[key]
        ax_hist.hist(np.clip(v[np.isfinite(v)], 1.0, None), bins=bins, histtype="stepfilled",
                     alpha=0.5, label=f"{key[:-3]} (p99 {np.nanpercentile(v, 99):.0f} µs)")
    ax_hist.set(title=f"loop timing over {len(t)} rows", xlabel="[µs]", ylabel="cycles",
                xscale="log", yscale="log")
    finish(fig, axes.ravel(), axes.ravel())
    return fig


def plot_telemetry(columns: dict[str, np.ndarray], title: str, path: Path) -> None:
    write_png(draw_telemetry(columns, title), path)
