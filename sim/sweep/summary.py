"""A sweep's summary: per configuration, the median, 90th percentile and worst of each metric
over its environments; printed, written as CSV and plotted. And how to redo one run alone."""

from __future__ import annotations

import shlex
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
import yaml

from sim.sweep.execute import OK
from sim.sweep.spec import HIGHER_IS_BETTER
from sim.sweep.store import ResultStore

STATS = {"median": 0.5, "p90": 0.9}
PRINTED = ("rms_position_error_m", "max_position_error_m", "rms_estimate_position_error_m")
COLUMN = 16
NOT_A_RESULT = ("realtime_factor", "wall_s", "seed", "kx", "ky", "ktheta")


def metric_columns(table: pd.DataFrame) -> list[str]:
    """The numeric metrics of the table (not its inputs, not timing)."""
    labels = {"key", "config_id", "configuration", "status", "reason", "worker"}
    return [c for c in table.columns
            if c not in labels and c not in NOT_A_RESULT and not c.startswith(("param.", "soil_",
                                                                                  "vehicle_"))
            and pd.api.types.is_numeric_dtype(table[c]) and table[c].notna().any()]


def summarise(table: pd.DataFrame) -> pd.DataFrame:
    """One row per configuration: runs, runs not ok, and median/p90/worst of each metric
    over its ok runs, p90 and worst from the metric's bad end (the largest error or count;
    the smallest of a HIGHER_IS_BETTER metric: its p90 is the value 90 % of runs beat)."""
    ok = table[table["status"] == OK]
    metrics = metric_columns(ok) if len(ok) else []
    rows = []
    for (cid, label), group in table.groupby(["config_id", "configuration"], sort=True):
        good = ok[ok["config_id"] == cid]
        row = {"config_id": cid, "configuration": label, "runs": len(group),
               "not_ok": int((group["status"] != OK).sum())}
        for m in metrics:
            values = good[m].dropna()
            for name, q in STATS.items():
                row[f"{m}_{name}"] = bad_end(values, m, q)
            row[f"{m}_worst"] = bad_end(values, m, 1.0)
        rows.append(row)
    return pd.DataFrame(rows)


def bad_end(values: pd.Series, metric: str, q: float) -> float:
    """The q-quantile counted from the metric's bad end (q = 1: the worst value): of the
    values themselves for an error or a count, of their negation if higher is better."""
    if not len(values):
        return float("nan")
    return float(values.quantile(1.0 - q if metric in HIGHER_IS_BETTER else q))


def text(summary: pd.DataFrame) -> str:
    """The printed table: position errors in cm."""
    shown = [m for m in PRINTED if f"{m}_median" in summary.columns]
    w = max([14, *(len(str(c)) + 2 for c in summary["configuration"])])
    head = f"{'configuration':<{w}}{'runs':>6}{'not ok':>7}" + "".join(
        f"{_short(m) + ' ' + s:>{COLUMN}}" for m in shown for s in ("median", "p90", "worst"))
    lines = [head + "   (cm)", "-" * len(head)]
    for _, r in summary.iterrows():
        cells = "".join(f"{100 * r[f'{m}_{s}']:>{COLUMN}.3f}"
                        for m in shown for s in ("median", "p90", "worst"))
        lines.append(f"{r['configuration']:<{w}}{r['runs']:>6d}{r['not_ok']:>7d}{cells}")
    return "\n".join(lines)


def _short(metric: str) -> str:
    return metric.removesuffix("_position_error_m").replace("rms_estimate", "est rms")


def plot(table: pd.DataFrame, path: Path, metric: str = "rms_position_error_m") -> None:
    """Each configuration's distribution of `metric` over its runs (cm), median and p90."""
    ok = table[table["status"] == OK]
    groups = [(label, 100 * g[metric].dropna().to_numpy())
              for label, g in ok.groupby("configuration", sort=False)] \
        if metric in table.columns else []
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(groups) + 3), 4.5))
    if groups:
        ax.boxplot([v for _, v in groups], whis=(0, 100))
        for i, (_, v) in enumerate(groups, start=1):
            ax.plot(i, pd.Series(v).quantile(0.9), "rv", label="p90" if i == 1 else None)
        ax.set_xticks(range(1, len(groups) + 1), [g for g, _ in groups], rotation=30,
                      ha="right", fontsize=8)
        ax.legend()
    ax.set_ylabel(f"{metric.removesuffix('_m')} [cm]")
    ax.set_title("per configuration: box = quartiles, whiskers = best and worst")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def reproduce(store: ResultStore, key: str, folder: Path) -> str:
    """Write the run's scenario and config as files and return the `crawlerd evaluate`
    command that runs it alone (its seed fixes its sensor noise)."""
    inputs = store.get(key)["inputs"]
    folder.mkdir(parents=True, exist_ok=True)
    scenario, config = folder / "scenario.yaml", folder / "config.yaml"
    scenario.write_text(yaml.safe_dump(inputs["scenario"], sort_keys=False))
    config.write_text(yaml.safe_dump(inputs["config"], sort_keys=False))
    args = ["crawlerd", "evaluate", "--scenario", str(scenario), "--controller",
            inputs["controller"], "--config", str(config), "--state", inputs["state"]]
    if inputs["estimator"]:
        args += ["--estimator", inputs["estimator"]]
    return shlex.join([*args, "--out", str(folder / "evaluate")])


def worst_runs(table: pd.DataFrame, metric: str = "rms_position_error_m") -> dict[str, str]:
    """Each configuration's worst ok run by `metric`: configuration label → run key."""
    if metric not in table.columns:  # no run was ok
        return {}
    ok = table[table["status"] == OK].dropna(subset=[metric])
    return {label: g.loc[g[metric].idxmax(), "key"]
            for label, g in ok.groupby("configuration", sort=False)}
