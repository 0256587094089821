"""A spec's runs: every configuration (controller × grid point × random draw) in every
environment (scenario × soil × vehicle × sensors × seed), as RunTasks of plain data.

Scenario files are read here but validated by the run itself, so a scenario the simulator
refuses is a row of the table with its reason, not the end of the sweep; the spec's own
mistakes (an unknown soil, a grid key the config does not have) stop it here, naming the
spec's file, line and key.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from daemon.config.schema import CrawlerdConfig, load_config
from daemon.config.trajectory_file import read_yaml
from daemon.config.yamlconf import ConfigError
from sim.scenario.files import load_soils
from sim.sweep.keys import RunTask
from sim.sweep.spec import LoadedSpec, NamedSoil, SampledSoils

GAINS = ("controller", "gains")


@dataclass(frozen=True)
class Configuration:
    """One controller with one set of config overrides; its runs are summarised together."""

    config_id: str
    controller: str
    overrides: dict[str, object]
    config: dict

    @property
    def label(self) -> str:
        params = " ".join(f"{k.rsplit('.', 1)[-1]}={v:.4g}" if isinstance(v, float)
                          else f"{k.rsplit('.', 1)[-1]}={v}" for k, v in self.overrides.items())
        return f"{self.controller} {params}".strip()


@dataclass(frozen=True)
class Environment:
    """One scenario on one soil, vehicle, sensor setup and noise seed."""

    scenario: dict
    labels: dict


def override(base: dict, overrides: dict[str, object]) -> dict:
    """The config data with dotted keys set. Gains keys of the other form (time constant,
    damping... against kx, ky, ktheta) replace the base's gains instead of joining them."""
    data = _copy(base)
    gains = {k.rsplit(".", 1)[-1] for k in overrides if k.startswith("controller.gains.")}
    if gains and not gains <= data["controller"]["gains"].keys():
        data["controller"]["gains"] = {}
    for dotted, value in overrides.items():
        node = data
        *parents, leaf = dotted.split(".")
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise KeyError(dotted)
        node[leaf] = value
    return data


def _copy(data):
    if isinstance(data, dict):
        return {k: _copy(v) for k, v in data.items()}
    return [_copy(v) for v in data] if isinstance(data, list) else data


def configurations(loaded: LoadedSpec, base: CrawlerdConfig,
                   extra: list[dict[str, object]] | None = None) -> list[Configuration]:
    """Controllers × grid points × random draws (or × `extra`, the tuner's trials)."""
    spec = loaded.spec
    keys = list(spec.grid)
    points = [dict(zip(keys, values, strict=True))
              for values in itertools.product(*spec.grid.values())]
    draws = _draws(loaded) if spec.random else [{}]
    base_data = base.model_dump(mode="json")
    out = []
    for controller in spec.controllers or [base.controller.kind]:
        for point, draw in itertools.product(points, extra or draws):
            overrides = point | draw
            # controller.kind stays the base's: the run is given the controller apart, as
            # `crawlerd evaluate --controller` is, so the printed command redoes it
            config = checked_config(loaded, base_data, overrides)
            out.append(Configuration(f"c{len(out):03d}", controller, overrides, config))
    return out


def _draws(loaded: LoadedSpec) -> list[dict[str, object]]:
    r = loaded.spec.random
    rng = np.random.default_rng(r.seed)
    draws = []
    for _ in range(r.count):
        draw = {}
        for key, d in r.params.items():
            u = rng.uniform(math.log(d.low), math.log(d.high)) if d.log else rng.uniform(
                d.low, d.high)
            draw[key] = math.exp(u) if d.log else float(u)
        draws.append(draw)
    return draws


def checked_config(loaded: LoadedSpec, base: dict, overrides: dict[str, object]) -> dict:
    """The overridden config, validated; a refusal names the spec key that caused it."""
    try:
        return CrawlerdConfig.model_validate(override(base, overrides)).model_dump(mode="json")
    except KeyError as exc:
        raise ConfigError(f"{_where_key(loaded, str(exc.args[0]))}: {exc.args[0]}: "
                          "not a section of the config") from None
    except ValidationError as exc:
        msgs = []
        for err in exc.errors(include_url=False):
            dotted = ".".join(str(p) for p in err["loc"] if not str(p).startswith("union:"))
            key = next((k for k in overrides if dotted.startswith(k) or k.startswith(dotted)),
                       dotted)
            what = "unknown key" if err["type"] == "extra_forbidden" else err["msg"]
            value = overrides.get(key, err.get("input"))
            msgs.append(f"{_where_key(loaded, key)}: {key} = {value!r}: {what}")
        raise ConfigError("\n".join(msgs)) from None


def _where_key(loaded: LoadedSpec, key: str) -> str:
    for section in ("grid", "random", "tune"):
        for loc in ((section, key), (section, "params", key), (section, "search", key)):
            if loc in loaded.lines:
                return loaded.where(*loc)
    return loaded.where()


def environments(loaded: LoadedSpec) -> list[Environment]:
    """Scenario files × soils × vehicles × sensor setups × seeds."""
    spec = loaded.spec
    axes = (_soils(loaded), spec.vehicles or [None], spec.sensors or [None], spec.seed_list())
    return [_environment(loaded, path, _raw_scenario(path), *point)
            for path in _scenario_files(loaded) for point in itertools.product(*axes)]


def _environment(loaded: LoadedSpec, path: Path, raw: dict, soil, vehicle, sensor,
                 seed: int) -> Environment:
    """The scenario file's data with the spec's soil, vehicle overrides, sensors, seed and
    duration cap set, and the labels that say which."""
    spec = loaded.spec
    data = _copy(raw)
    labels = {"scenario": str(raw.get("name", path.stem)), "scenario_file": str(path)}
    if soil is not None:
        name, value, params = soil
        data |= {"soil": value, "name": f"{labels['scenario']}@{name}"}
        labels |= {"soil": name} | {f"soil_{k}": v for k, v in params.items()}
    else:
        labels["soil"] = raw["soil"] if isinstance(raw.get("soil"), str) else "inline"
    if vehicle is not None:
        given = vehicle.model_dump(exclude_none=True)
        data["vehicle"] = {**(data.get("vehicle") or {}), **given}
        labels |= {f"vehicle_{k}": v for k, v in given.items()}
    if spec.state == "estimated":
        data["sensors"] = _sensors(data.get("sensors"), sensor, seed)
        labels |= {"sensors": _sensors_label(data["sensors"]), "seed": seed}
    if spec.duration_s is not None:
        data["duration_s"] = _capped(data, spec.duration_s)
    return Environment(data, labels)


def _scenario_files(loaded: LoadedSpec) -> list[Path]:
    files: list[Path] = []
    for i, pattern in enumerate(loaded.spec.scenarios):
        found = loaded.resolve_path(pattern)
        if not found:
            raise ConfigError(f"{loaded.where('scenarios', i)}: scenarios[{i}] = {pattern!r}: "
                              "no such file (relative to the spec, else to the config folder)")
        files += [p for p in found if p not in files]
    return files


def _raw_scenario(path: Path) -> dict:
    data, _ = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: not a scenario file (a mapping of name, soil, trajectory)")
    return data


def _soils(loaded: LoadedSpec) -> list[tuple[str, object, dict] | None]:
    """(label, the scenario's `soil:` value, its parameters) per soil of the spec."""
    entries = loaded.spec.soils
    if entries is None:
        return [None]
    catalogue = load_soils()
    out: list[tuple[str, object, dict] | None] = []
    for i, entry in enumerate(entries):
        if isinstance(entry, str):
            if entry not in catalogue:
                known = ", ".join(sorted(catalogue))
                raise ConfigError(f"{loaded.where('soils', i)}: soils[{i}] = {entry!r}: not in "
                                  f"the soil catalogue; known soils: {known}")
            s = catalogue[entry]
            out.append((entry, entry, {"cohesion_kpa": s.cohesion_pa / 1e3,
                                       "friction_angle_deg": math.degrees(s.friction_angle_rad),
                                       "shear_modulus_m": s.shear_modulus_m}))
        elif isinstance(entry, NamedSoil):
            value = entry.model_dump(exclude_none=True, exclude={"name", "description"})
            out.append((entry.name, value, value))
        else:
            out += _sampled(entry, i)
    return out


def _sampled(entry: SampledSoils, index: int) -> list[tuple[str, object, dict]]:
    rng = np.random.default_rng(entry.seed)
    out = []
    for n in range(entry.count):
        value = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in entry.sample.items()}
        out.append((f"sampled{index}.{n}", value, value))
    return out


def _sensors(block: object, chosen: object, seed: int) -> dict:
    """The scenario's `sensors:` block (or the spec's choice) with the run's noise seed."""
    given = chosen if chosen is not None else block
    if given is None:
        return {"seed": seed}
    if isinstance(given, str):
        return {"gnss": given, "seed": seed}
    data = given if isinstance(given, dict) else given.model_dump(mode="json",
                                                                   exclude_defaults=True)
    return {**_copy(data), "seed": seed}


def _sensors_label(block: dict) -> str:
    names = [v if isinstance(v, str) else "inline"
             for v in (block.get("gnss", "default"), block.get("imu", "default"))]
    return "/".join(names)


def _capped(data: dict, cap_s: float) -> float:
    """min(cap, the scenario's duration, its waypoints' span) where those can be read."""
    try:
        points = data["trajectory"]["waypoints"]
        span = float(points[-1][0]) - float(points[0][0])
    except (KeyError, IndexError, TypeError, ValueError):
        span = math.inf
    given = data.get("duration_s")
    return min(cap_s, span, given if isinstance(given, int | float) else math.inf)


def tasks(loaded: LoadedSpec, configs: list[Configuration],
          envs: list[Environment]) -> list[RunTask]:
    spec = loaded.spec
    out = []
    for c in configs:
        gains = CrawlerdConfig.model_validate(c.config).controller.gains.resolve()
        labels = {"config_id": c.config_id, "configuration": c.label,
                  "controller": c.controller, "state": spec.state,
                  "estimator": _estimator(spec.state, spec.estimator, c.config),
                  "kx": gains.kx, "ky": gains.ky, "ktheta": gains.ktheta}
        labels |= {f"param.{k}": v for k, v in c.overrides.items()}
        for env in envs:
            out.append(RunTask(env.scenario, c.config, c.controller, spec.state,
                               spec.estimator, labels | env.labels))
    return out


def _estimator(state: str, chosen: str | None, config: dict) -> str:
    if state != "estimated":
        return ""
    return chosen or config["estimator"]["kind"]


def base_config(loaded: LoadedSpec) -> CrawlerdConfig:
    """The spec's `config:` file (relative to the spec), or config/default.yaml."""
    name = loaded.spec.config
    if name is None:
        return load_config()
    path = Path(name) if Path(name).is_absolute() else loaded.path.parent / name
    return load_config(path)
