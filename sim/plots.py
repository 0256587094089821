"""Figures in the style of the paper's Figure 6: paths, error over time, virtual model."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from sim.lockstep import RunResult


def plot_scenario(results: list[RunResult], path: Path) -> None:
    """One PNG: desired and actual paths, position error vs time, virtual model vs time."""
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
        if r.controller == "proposed":
            t = a[:, ci["t_s"]]
            for key, true, style in (("model_x", "true_x", "C0"), ("model_y", "true_y", "C1"),
                                     ("model_tread", "true_tread", "C2")):
                ax_model.plot(t, a[:, ci[key]], style, lw=1.2, label=f"{key[6:]} used")
                ax_model.plot(t, a[:, ci[true]], style, lw=0.6, ls=":", label=f"{key[6:]} true")
    ax_path.set(title=f"{results[0].scenario}: paths", xlabel="x [m]", ylabel="y [m]")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_err.set(title="position error |p_o − p_od|", xlabel="t [s]", ylabel="error [m]")
    ax_model.set(title="virtual model (proposed): x_ō, y_ō, T̄", xlabel="t [s]",
                 ylabel="[m]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_demo(daemon, truth, records, path: Path) -> None:
    """The real-time run: desired, true and estimated paths; true error; loop timing."""
    import numpy as np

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
    ax_path.set(title="paths", xlabel="x [m]", ylabel="y [m]")
    ax_path.set_aspect("equal", adjustable="datalim")
    err_t, err = [], []
    for s in truth:
        t = traj.start_s + s.t_s - start
        if traj.start_s <= t <= traj.end_s:
            d = traj.at(t)
            err_t.append(t)
            err.append(float(np.hypot(d.x_m - s.pose.x_m, d.y_m - s.pose.y_m)))
    ax_err.plot(err_t, err, lw=1.2)
    ax_err.set(title="position error of the true vehicle", xlabel="t [s]", ylabel="[m]")
    jitter = daemon.stats.jitter
    edges = np.arange(len(jitter.bins))
    used = edges[np.asarray(jitter.bins) > 0]
    top = int(used.max()) + 2 if used.size else 10
    ax_time.bar(edges[:top], jitter.bins[:top], width=1.0)
    ax_time.set_yscale("log")
    ax_time.set(title=f"period jitter (p99 {jitter.percentile(0.99):.0f} µs)",
                xlabel="start lateness [µs]", ylabel="cycles")
    for ax in (ax_path, ax_err, ax_time):
        ax.grid(True, alpha=0.3)
    ax_path.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
