"""The paper's direct method against the EKF, closed loop (`proposed`), at GNSS 1, 5, 10 Hz.

Every run uses the scenario's sensors with only the GNSS rate changed (RTK σ and latency),
so a row differs from its neighbour in one thing.

    python -m tests.bench_estimator --table [--scenario NAME ...]
"""

from __future__ import annotations

from daemon.config.schema import load_config
from sim.lockstep.run import run
from sim.scenario.files import load_scenario, shipped_scenarios

RATES_HZ = (1.0, 5.0, 10.0)
ESTIMATORS = ("direct", "filter")


def rows(names: list[str] | None = None) -> list[dict]:
    config = load_config()
    out = []
    for path in shipped_scenarios():
        if names and path.stem not in names:
            continue
        base = load_scenario(path)
        for rate in RATES_HZ:
            gnss = base.sensors.gnss.model_copy(update={"rate_hz": rate})
            scenario = base.with_sensors(base.sensors.model_copy(update={"gnss": gnss}))
            for estimator in ESTIMATORS:
                m = run(scenario, "proposed", config, state="estimated",
                        estimator=estimator).metrics()
                out.append(m | {"gnss_rate_hz": rate})
    return out


def print_table(names: list[str] | None = None) -> None:
    head = (f"{'scenario':<14}{'GNSS Hz':>8}{'estimator':>10}{'track cm':>10}{'est cm':>8}"
            f"{'x_ō cm':>8}{'y_ō cm':>8}{'T̄ cm':>8}")
    print(head)
    print("-" * len(head))
    for m in rows(names):
        err = m["rms_virtual_model_error"]
        model = "".join(f"{100 * err[k]:>8.2f}" if err[k] is not None else f"{'-':>8}"
                        for k in ("x_m", "y_m", "tread_m"))
        print(f"{m['scenario']:<14}{m['gnss_rate_hz']:>8.0f}{m['estimator']:>10}"
              f"{100 * m['rms_position_error_m']:>10.2f}"
              f"{100 * m['rms_estimate_position_error_m']:>8.2f}{model}", flush=True)


TARGET_SOILS = ("dry_clay", "loose_sand", "sandy_loam_15", "clayey_soil_55")


def print_targets(names: list[str] | None = None,
                  soils: tuple[str, ...] = TARGET_SOILS) -> None:
    """The issue's targets per scenario and soil: proposed on estimated state (EKF, RTK)
    against proposed on truth (≤ 2×) and conventional on the same estimator (≤ 1/3)."""
    from sim.scenario.files import load_soils

    config = load_config()
    catalogue = load_soils()
    head = (f"{'scenario':<14}{'soil':<16}{'truth cm':>9}{'est cm':>8}{'conv est cm':>12}"
            f"{'est/truth':>10}{'est/conv':>9}")
    print(head)
    print("-" * len(head))
    for path in shipped_scenarios():
        if names and path.stem not in names:
            continue
        for soil in soils:
            scenario = load_scenario(path).with_soil(catalogue[soil])
            truth = run(scenario, "proposed", config).rms_position_error_m
            est = run(scenario, "proposed", config, state="estimated").rms_position_error_m
            conv = run(scenario, "conventional", config,
                       state="estimated").rms_position_error_m
            print(f"{path.stem:<14}{soil:<16}{100 * truth:>9.2f}{100 * est:>8.2f}"
                  f"{100 * conv:>12.2f}{est / truth:>10.1f}{est / conv:>9.2f}", flush=True)


def print_outages(names: list[str] | None = None, outage_s: float = 10.0,
                  margin_s: float = 2.0) -> None:
    """Dead reckoning through a GNSS outage of `outage_s`, the latest one that ends
    `margin_s` before each shipped scenario does (so the filter learned for longest)."""
    config = load_config()
    head = (f"{'scenario':<14}{'outage s':>14}{'distance m':>11}{'drift cm':>9}{'drift %':>8}"
            f"{'track cm':>9}")
    print(head)
    print("-" * len(head))
    for path in shipped_scenarios():
        if names and path.stem not in names:
            continue
        base = load_scenario(path)
        end = base.trajectory.start_s + base.duration_s - margin_s
        window = (round(end - outage_s, 1), round(end, 1))
        scenario = base.with_sensors(base.sensors.model_copy(update={"gnss_outages": (window,)}))
        m = run(scenario, "proposed", config, state="estimated").metrics()
        drift, dist = m["outage_drift_m"], m["outage_distance_m"]
        print(f"{path.stem:<14}{f'{window[0]}–{window[1]}':>14}{dist:>11.2f}"
              f"{100 * drift:>9.2f}{100 * drift / dist:>8.2f}"
              f"{100 * m['rms_position_error_m']:>9.2f}", flush=True)
