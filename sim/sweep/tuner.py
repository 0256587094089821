"""`crawlerd tune`: search the config keys of the spec's `tune.search` (the gains, in either
form, and optionally the filter's settings) for the best robust objective over the spec's
runs: by default the 90th percentile of the RMS position error over soils × paths × seeds.

Optuna's TPE sampler (seeded) proposes `parallel` trials at a time; every run of every trial
of a batch is one Dask task, so a batch fills the cluster. Runs go through the sweep's result
store, so a tune interrupted and started again redoes no run it had (the same seed asks the
same trials). A fraction of the paths and of the soils is held out: the tuned gains and the
config's own (baseline) gains are both reported on those runs, which no trial saw.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import yaml
from tqdm import tqdm

from daemon.config.yamlconf import ConfigError
from sim.sweep import expand
from sim.sweep.execute import OK
from sim.sweep.expand import Configuration, Environment
from sim.sweep.keys import code_version
from sim.sweep.runner import run_tasks
from sim.sweep.spec import LoadedSpec
from sim.sweep.store import ResultStore
from sim.sweep.summary import bad_end

FAILED_OBJECTIVE = 1e3  # what a trial with a run not ok scores: worse than any real error (m)


@dataclass
class TuneOutcome:
    best: dict[str, float]
    trials: pd.DataFrame        # number, params, objective
    held_out: pd.DataFrame      # per gains (tuned, baseline) and split: runs, median/p90/worst
    files: list[Path]


def split(loaded: LoadedSpec, envs: list[Environment]) -> tuple[list[Environment],
                                                               list[Environment]]:
    """(training, held out): the held-out paths and soils are drawn by `holdout.seed`; a run
    is held out when its path or its soil is."""
    h = loaded.spec.tune.holdout
    rng = np.random.default_rng(h.seed)
    held = {}
    for axis, fraction in (("scenario", h.paths), ("soil", h.soils)):
        names = sorted({e.labels[axis] for e in envs})
        n = min(len(names) - 1, math.ceil(fraction * len(names))) if fraction > 0 else 0
        held[axis] = set(rng.choice(names, size=n, replace=False)) if n > 0 else set()
    out = [e for e in envs if e.labels["scenario"] in held["scenario"]
           or e.labels["soil"] in held["soil"]]
    return [e for e in envs if e not in out], out


def objective(table: pd.DataFrame, metric: str, quantile: float) -> float:
    """What the tuner minimises: the metric's quantile (an error: Objective)."""
    if len(table) == 0 or (table["status"] != OK).any():
        return FAILED_OBJECTIVE
    return bad_end(table[metric], metric, quantile)


class Tuner:
    def __init__(self, loaded: LoadedSpec, out: Path, client=None) -> None:
        if loaded.spec.tune is None:
            raise ConfigError(f"{loaded.where()}: missing key 'tune' (trials, search, ...)")
        if len(loaded.spec.controllers or ["the config's"]) != 1:
            raise ConfigError(f"{loaded.where('controllers')}: controllers: the tuner tunes "
                              "one controller")
        if loaded.spec.grid or loaded.spec.random:
            raise ConfigError(f"{loaded.where('grid' if loaded.spec.grid else 'random')}: "
                              "grid and random are the sweep's; the tuner draws its own trials")
        self.loaded = loaded
        self.tune = loaded.spec.tune
        self.base = expand.base_config(loaded)
        self.store = ResultStore(out)
        self.client = client
        self.code = code_version()
        self.train, self.held = split(loaded, expand.environments(loaded))
        parallel = sum(client.nthreads().values()) if client is not None else 1
        self.parallel = self.tune.parallel or parallel

    def configuration(self, overrides: dict, config_id: str) -> Configuration:
        (c,) = expand.configurations(self.loaded, self.base, extra=[overrides])
        return dataclasses.replace(c, config_id=config_id)

    def evaluate(self, configs: list[Configuration], envs: list[Environment]) -> pd.DataFrame:
        """Every config in every environment, from the store or run on the cluster."""
        tasks = expand.tasks(self.loaded, configs, envs)
        keyed = [(t.key(self.code), t) for t in tasks]
        run_tasks(keyed, self.store, self.code, self.client, show_progress=False)
        return self.store.table(keyed)

    def search(self, show_progress: bool = True) -> pd.DataFrame:
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        sampler = optuna.samplers.TPESampler(seed=self.tune.seed, multivariate=True)
        study = optuna.create_study(direction="minimize", sampler=sampler)
        o = self.tune.objective
        rows = []
        with tqdm(total=self.tune.trials, unit="trial", disable=not show_progress) as bar:
            while len(rows) < self.tune.trials:
                batch = [study.ask() for _ in range(min(self.parallel,
                                                        self.tune.trials - len(rows)))]
                params = [self._suggest(t) for t in batch]
                configs = [self.configuration(p, f"t{t.number:04d}")
                           for t, p in zip(batch, params, strict=True)]
                table = self.evaluate(configs, self.train)
                for trial, p, c in zip(batch, params, configs, strict=True):
                    value = objective(table[table["config_id"] == c.config_id], o.metric,
                                      o.quantile)
                    study.tell(trial, value)
                    rows.append({"trial": trial.number, **p, "objective": value})
                bar.update(len(batch))
                bar.set_postfix(best=f"{min(r['objective'] for r in rows):.4g}")
        return pd.DataFrame(rows)

    def _suggest(self, trial) -> dict[str, float]:
        return {k: trial.suggest_float(k, d.low, d.high, log=d.log)
                for k, d in self.tune.search.items()}

    def compare(self, best: dict[str, float]) -> pd.DataFrame:
        """The tuned and the baseline configs on the training and the held-out runs."""
        tuned, baseline = self.configuration(best, "tuned"), self.configuration({}, "baseline")
        o = self.tune.objective
        rows = []
        for name, envs in (("training", self.train), ("held out", self.held)):
            if not envs:
                continue
            table = self.evaluate([tuned, baseline], envs)
            for c in (tuned, baseline):
                t = table[table["config_id"] == c.config_id]
                ok = t[t["status"] == OK][o.metric]
                rows.append({"runs": name, "gains": c.config_id, "n": len(t),
                             "not_ok": int((t["status"] != OK).sum()),
                             "median": ok.median(),
                             quantile_column(o.quantile): bad_end(ok, o.metric, o.quantile),
                             "worst": bad_end(ok, o.metric, 1.0),
                             **_gains(c)})
        return pd.DataFrame(rows)


def quantile_column(q: float) -> str:
    return f"p{round(100 * q)}"


def _gains(c: Configuration) -> dict[str, float]:
    g = c.config["controller"]["gains"]
    return {f"gains.{k}": v for k, v in g.items()}


def snippet(best: dict[str, float]) -> str:
    """The winning keys as a config fragment (controller.gains, and any other searched key)."""
    tree: dict = {}
    for dotted, value in best.items():
        node = tree
        *parents, leaf = dotted.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return yaml.safe_dump(tree, sort_keys=False)


def convergence_plot(trials: pd.DataFrame, baseline: float, path: Path, label: str) -> None:
    shown = trials["objective"].where(trials["objective"] < FAILED_OBJECTIVE)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(trials["trial"], 100 * shown, "o", ms=3, alpha=0.5, label="trial")
    ax.plot(trials["trial"], 100 * trials["objective"].cummin(), "-", label="best so far")
    ax.axhline(100 * baseline, color="k", ls="--", label="baseline gains")
    ax.set_xlabel("trial")
    ax.set_ylabel(f"{label} [cm]")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def tune(loaded: LoadedSpec, out: Path, client=None, show_progress: bool = True) -> TuneOutcome:
    tuner = Tuner(loaded, out, client)
    trials = tuner.search(show_progress)
    best_row = trials.loc[trials["objective"].idxmin()]
    best = {k: float(f"{best_row[k]:.6g}") for k in tuner.tune.search}  # as tuned.yaml has them
    held = tuner.compare(best)
    o = tuner.tune.objective
    label = f"p{round(100 * o.quantile)} {o.metric}"
    baseline = held[(held["runs"] == "training") & (held["gains"] == "baseline")]
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "tuned.yaml", out / "trials.csv", out / "held_out.csv", out / "convergence.png",
             out / "report.md"]
    files[0].write_text(snippet(best))
    trials.to_csv(files[1], index=False)
    held.to_csv(files[2], index=False)
    convergence_plot(trials, float(baseline.iloc[0][quantile_column(o.quantile)])
                     if len(baseline) else math.nan, files[3], label)
    files[4].write_text(report_text(tuner, best, held, label))
    return TuneOutcome(best, trials, held, files)


def report_text(tuner: Tuner, best: dict, held: pd.DataFrame, label: str) -> str:
    held_names = sorted({f"{e.labels['scenario']}@{e.labels['soil']}" for e in tuner.held})
    return "\n".join([
        "# crawlerd tune", "",
        f"Objective: {label} over {len(tuner.train)} training runs per trial, "
        f"{tuner.tune.trials} trials (TPE, seed {tuner.tune.seed}).", "",
        "Tuned (`tuned.yaml`):", "", "```yaml", snippet(best).rstrip(), "```", "",
        f"Held out ({len(tuner.held)} runs): {', '.join(held_names) or 'none'}. Baseline: the "
        f"spec's config ({tuner.loaded.spec.config or 'config/default.yaml'}) as it is. "
        f"Errors in m.", "",
        "```", held.to_string(index=False), "```", "", "![convergence](convergence.png)", ""])
