"""Sweep and tune spec files: what to run, as a strict YAML schema.

Every error names the spec file, the line and the key (daemon/config/yamlconf.py). The spec
names the environments (scenario files or globs × soils × vehicles × sensors × seeds) and the
configurations (controllers × a grid and/or random draws of config keys); a sweep runs each
configuration in each environment.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Discriminator, Field, Tag, field_validator, model_validator

from daemon.config.paths import config_dir
from daemon.config.trajectory_file import read_yaml
from daemon.config.yamlconf import Loc, Strict, name_or_inline, validate
from sim.scenario.files import SensorsSpec, SoilSpec, VehicleOverrides

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Scalar = bool | int | float | str | None
ConfigKey = Annotated[str, Field(pattern=r"^[a-z_]+(\.[a-z_0-9]+)+$")]
# metrics.json's keys, flattened (sim/lockstep/results.py, estimated.py, mission_score.py)
Metric = Literal["rms_position_error_m", "max_position_error_m", "rms_heading_error_rad",
                 "final_position_error_m", "realtime_factor", "rms_estimate_position_error_m",
                 "rms_virtual_model_error_x_m", "rms_virtual_model_error_y_m",
                 "rms_virtual_model_error_tread_m", "gnss_rejected", "gnss_downgraded",
                 "nees_pose_mean",
                 "outage_drift_m", "outage_distance_m", "newton_unconverged_steps",
                 "newton_worst_residual", "cross_track_rms_m", "stop_position_error_m",
                 "pivot_heading_overshoot_deg", "pivot_centre_drift_m", "time_to_complete_s",
                 "path_speed_ratio"]
HIGHER_IS_BETTER = frozenset({"path_speed_ratio"})
"""Metrics where a larger value is the better run (1: the mission as fast as planned); every
other metric is an error or a count, smaller is better."""
SoilKey = Literal["cohesion_kpa", "friction_angle_deg", "shear_modulus_m", "sinkage_exponent",
                  "k_c_kn_per_m_n1", "k_phi_kn_per_m_n2"]


class NamedSoil(SoilSpec):
    """An inline soil with the name it gets in the table."""

    name: str


class SampledSoils(Strict):
    """`count` soils drawn uniformly in [low, high] per key, from `seed`."""

    sample: dict[SoilKey, tuple[Finite, Finite]]
    count: Annotated[int, Field(ge=1, le=10_000)]
    seed: Annotated[int, Field(ge=0)] = 0

    @model_validator(mode="after")
    def _strength_keys(self) -> SampledSoils:
        missing = {"cohesion_kpa", "friction_angle_deg", "shear_modulus_m"} - self.sample.keys()
        if missing:
            raise ValueError(f"sample needs a range for {', '.join(sorted(missing))}")
        if any(lo > hi for lo, hi in self.sample.values()):
            raise ValueError("each range is [low, high] with low <= high")
        return self


def _soil_form(value: object) -> str:
    if isinstance(value, str):
        return "union:name"
    return "union:sampled" if isinstance(value, dict) and "sample" in value else "union:inline"


SoilEntry = Annotated[
    Annotated[str, Tag("union:name")] | Annotated[NamedSoil, Tag("union:inline")]
    | Annotated[SampledSoils, Tag("union:sampled")],
    Discriminator(_soil_form)]


class Distribution(Strict):
    """One sampled config key: uniform or log-uniform in [low, high]."""

    low: Finite
    high: Finite
    log: bool = False

    @model_validator(mode="after")
    def _ordered(self) -> Distribution:
        if not self.low < self.high:
            raise ValueError("need low < high")
        if self.log and self.low <= 0:
            raise ValueError("log: true needs low > 0")
        return self


class RandomConfigs(Strict):
    """`count` configurations with each key of `params` drawn from its distribution."""

    count: Annotated[int, Field(ge=1, le=100_000)]
    seed: Annotated[int, Field(ge=0)] = 0
    params: dict[ConfigKey, Distribution]


class Objective(Strict):
    """The tuner's robust objective: this quantile of this metric over the training runs,
    minimised: an error or a count, not a HIGHER_IS_BETTER metric."""

    metric: Metric = "rms_position_error_m"
    quantile: Annotated[float, Field(ge=0, le=1)] = 0.9

    @field_validator("metric")
    @classmethod
    def _an_error(cls, metric: str) -> str:
        if metric in HIGHER_IS_BETTER:
            raise ValueError(f"{metric} is better when higher; the tuner minimises its "
                             "objective: choose an error or a count")
        return metric


class Holdout(Strict):
    """Fractions of the paths and of the soils kept out of the tuning, drawn from `seed`."""

    paths: Annotated[float, Field(ge=0, lt=1)] = 0.2
    soils: Annotated[float, Field(ge=0, lt=1)] = 0.25
    seed: Annotated[int, Field(ge=0)] = 0


class TuneSection(Strict):
    trials: Annotated[int, Field(ge=1, le=100_000)] = 40
    parallel: Annotated[int, Field(ge=1, le=1000)] | None = None  # default: the workers
    seed: Annotated[int, Field(ge=0)] = 0
    objective: Objective = Objective()
    holdout: Holdout = Holdout()
    search: dict[ConfigKey, Distribution]


class SweepSpec(Strict):
    scenarios: list[str] = Field(min_length=1)
    soils: list[SoilEntry] | None = None            # default: each scenario's own soil
    vehicles: list[VehicleOverrides] | None = None  # default: each scenario's own vehicle
    sensors: list[name_or_inline(SensorsSpec)] | None = None  # default: the scenario's
    seeds: Annotated[int, Field(ge=1, le=100_000)] | list[Annotated[int, Field(ge=0)]] = 1
    controllers: list[Literal["proposed", "proposed-ff", "conventional", "fixed-icr",
                              "pure-pursuit"]] | None = None   # default: the config's kind
    config: str | None = None                       # default: config/default.yaml
    state: Literal["truth", "estimated"] = "truth"
    estimator: Literal["filter", "direct"] | None = None
    duration_s: Positive | None = None              # cap on each scenario's duration
    grid: dict[ConfigKey, list[Scalar]] = Field(default_factory=dict)
    random: RandomConfigs | None = None
    metrics: list[Metric] | None = None             # default: every metric
    tune: TuneSection | None = None

    @model_validator(mode="after")
    def _seeds_need_noise(self) -> SweepSpec:
        if self.state == "truth" and self.seed_list() != [0]:
            raise ValueError("seeds draw sensor noise; state: truth has none "
                             "(use state: estimated, or drop seeds)")
        if any(not values for values in self.grid.values()):
            raise ValueError("grid: every key needs at least one value")
        return self

    def seed_list(self) -> list[int]:
        return list(range(self.seeds)) if isinstance(self.seeds, int) else list(self.seeds)


class LoadedSpec:
    """A validated spec with where it came from: its folder and each key's line."""

    def __init__(self, spec: SweepSpec, path: Path, lines: dict[Loc, int]) -> None:
        self.spec = spec
        self.path = path
        self.lines = lines

    def where(self, *loc: str | int) -> str:
        """`file:line` of a key (or of its nearest parent)."""
        for n in range(len(loc), -1, -1):
            if loc[:n] in self.lines:
                return f"{self.path}:{self.lines[loc[:n]]}"
        return str(self.path)

    def resolve_path(self, name: str) -> list[Path]:
        """A file or glob, relative to the spec's folder, else to the config folder."""
        for base in (self.path.parent, config_dir()):
            if Path(name).is_absolute():
                found = sorted(Path("/").glob(name.lstrip("/")))
            else:
                found = sorted(base.glob(name))
            if found:
                return found
        return []


def load_spec(path: Path) -> LoadedSpec:
    """Read and validate a spec; a ConfigError names the file, the line and the key."""
    data, lines = read_yaml(path)
    return LoadedSpec(validate(SweepSpec, data, str(path), lines), path, lines)
