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
