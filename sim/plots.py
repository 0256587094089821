"""Figures in the style of the paper's Figure 6 from the simulator's runs: paths, error over
time, virtual model (the offline evaluation); paths, true error and loop timing (the demo)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from daemon.telemetry.plot import MODEL_STYLES, finish, path_axes, timing_histogram, write_png
from sim.hardware.truth_trace import true_errors
from sim.lockstep.results import RunResult

#: The controllers that use the online model (fixed-icr's is constant; conventional and the
#: pursuits have none): the model panel shows the first of them in a figure.
LEARNING = ("proposed", "proposed-ff")


def plot_scenario(results: list[RunResult], path: Path, pivots: Sequence = ()) -> None:
    """One PNG: desired and actual paths, position error vs time, virtual model vs time;
    a path's pivots (daemon/core/path/segments.py Pivot) marked on the map and shaded in
    time."""
    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    ax_path, ax_err, ax_model = axes
    first = results[0].trace.array()
    cols = results[0].trace.columns
    ci = {name: i for i, name in enumerate(cols)}
    ax_path.plot(first[:, ci["x_d"]], first[:, ci["y_d"]], "k--", lw=1.5, label="desired")
    for r in results:
        a = r.trace.array()
        ax_path.plot(a[:, ci["x"]], a[:, ci["y"]], lw=1.2, label=r.controller)
        ax_err.plot(a[:, ci["t_s"]], a[:, ci["error_m"]], lw=1.2,
                    label=f"{r.controller} (rms {r.rms_position_error_m * 100:.1f} cm)")
    modelled = next((r for r in results if r.controller in LEARNING), None)
    if modelled is not None:
        a = modelled.trace.array()
        t = a[:, ci["t_s"]]
        for name, style in MODEL_STYLES:
            ax_model.plot(t, a[:, ci[f"model_{name}"]], style, lw=1.2, label=f"{name} used")
            ax_model.plot(t, a[:, ci[f"true_{name}"]], style, lw=0.6, ls=":",
                          label=f"{name} true")
    for k, p in enumerate(pivots):
        ax_path.plot(p.x_m, p.y_m, "kx", ms=8, label="pivot" if k == 0 else None)
        for ax in (ax_err, ax_model):
            ax.axvspan(p.start_s, p.end_s, color="0.85", lw=0)
    path_axes(ax_path, f"{results[0].scenario}: paths")
    ax_err.set(title="position error |p_o − p_od|", xlabel="t [s]", ylabel="error [m]")
    ax_model.set(title=f"virtual model ({modelled.controller if modelled else 'none learnt'}):"
                       " x_ō, y_ō, T̄", xlabel="t [s]", ylabel="[m]")
    finish(fig, axes, axes)
    write_png(fig, path)


def plot_demo(daemon, truth, records, path: Path) -> None:
    """The real-time run: desired, true and estimated paths; true error; loop timing."""
    traj, start = daemon.trajectory, daemon.start_s
    fig, (ax_path, ax_err, ax_time) = plt.subplots(1, 3, figsize=(16, 5))
    ts = np.linspace(traj.start_s, traj.end_s, 600)
    desired = [traj.at(float(t)) for t in ts]
    ax_path.plot([d.x_m for d in desired], [d.y_m for d in desired], "k--", lw=1.5,
                 label="desired")
    ax_path.plot([s.pose.x_m for s in truth], [s.pose.y_m for s in truth], lw=1.2,
                 label="vehicle (truth)")
    est = [r.estimate for r in records if r.estimate is not None]
    ax_path.plot([e.pose.x_m for e in est], [e.pose.y_m for e in est], lw=0.8, ls=":",
                 label="daemon's estimate")
    path_axes(ax_path, "paths")
    errors = true_errors(records, truth, math.inf)
    ax_err.plot([t - start for t, _ in errors], [e for _, e in errors], lw=1.2)
    ax_err.set(title="position error of the true vehicle", xlabel="t since start [s]",
               ylabel="[m]")
    jitter = daemon.stats.jitter
    timing_histogram(ax_time, jitter.bins, "lateness")
    ax_time.set(title=f"period jitter (p99 {jitter.percentile(0.99):.0f} µs)",
                xlabel="start lateness [µs]", ylabel="cycles")
    finish(fig, (ax_path, ax_err, ax_time), (ax_path,))
    write_png(fig, path)
