"""`crawlerd` command line. Exit codes: 0 ok, 1 the job ran and failed, 2 bad usage,
78 (EX_CONFIG) a configuration or scenario file was refused."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from daemon.controllers import CONTROLLER_NAMES
from daemon.estimate import ESTIMATORS
from daemon.yamlconf import ConfigError

EXIT_FAILED = 1
EXIT_CONFIG = 78


def _evaluate(args: argparse.Namespace) -> int:
    from daemon.config import load_config
    from daemon.evaluate import DEFAULT_CONTROLLERS, evaluate, table
    from sim.scenario import load_scenario, load_soils, shipped_scenarios

    config = load_config(args.config)
    soils = load_soils()
    paths = args.scenario or shipped_scenarios()
    scenarios = [load_scenario(Path(p), soils) for p in paths]
    controllers = args.controller or list(DEFAULT_CONTROLLERS)
    results = evaluate(scenarios, controllers, config, args.out, show_progress=not args.quiet,
                       state=args.state, estimator=args.estimator)
    print(table(results))
    print(f"wrote {args.out / 'metrics.json'} and {len(scenarios)} plot(s) in {args.out}")
    return 0


def _sim(args: argparse.Namespace) -> int:
    import logging

    from sim.service import run_sim
    from sim.sim_config import load_sim_config

    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(name)s %(levelname)s: %(message)s")
    logging.getLogger("canopen").setLevel(logging.WARNING)  # a line per SDO transfer
    return run_sim(load_sim_config(args.config), args.scenario)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="crawlerd",
        description="Tracking controller for tracked vehicles: a Kanayama law on a virtual "
                    "wheeled robot whose centre and tread follow the measured slip.",
        epilog="Exit codes: 0 ok, 1 failed, 2 bad usage, 78 configuration refused.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    ev = sub.add_parser(
        "evaluate", help="run scenarios offline against the track-soil simulator",
        description="Run each scenario with each controller in lockstep with the simulated "
                    "vehicle (state from the simulator's truth through the low-pass filter, as "
                    "in the paper, or with --state estimated from an estimator fed by the "
                    "scenario's simulated encoders, IMU and GNSS) and write DIR/metrics.json "
                    "and one Figure-6 style PNG per scenario.")
    ev.add_argument("--scenario", action="append", type=Path, metavar="FILE",
                    help="scenario YAML (repeatable; default: every config/scenarios/*.yaml)")
    ev.add_argument("--controller", action="append", choices=CONTROLLER_NAMES,
                    help="controller to run (repeatable; default: proposed and conventional)")
    ev.add_argument("--config", type=Path, metavar="FILE",
                    help="daemon config: gains, filter, limits (default: config/default.yaml)")
    ev.add_argument("--state", choices=("truth", "estimated"), default="truth",
                    help="what the controller sees: the simulator's truth (default, the "
                         "paper's setting) or an estimate from the simulated sensors")
    ev.add_argument("--estimator", choices=ESTIMATORS,
                    help="with --state estimated: the EKF (filter) or the paper's direct "
                         "method (direct); default: the config's estimator.kind")
    ev.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(func=_evaluate)
    sim = sub.add_parser(
        "sim", help="run the simulated vehicle in real time, as hardware on CAN and MAVLink",
        description="Run the simulated vehicle as its own process: one emulated CiA 402 drive "
                    "per track on the CAN bus of the config's sim: section, GPS/IMU over "
                    "MAVLink, until SIGTERM or SIGINT (exit 0).")
    sim.add_argument("--config", type=Path, required=True, metavar="FILE",
                     help="YAML file with a sim: section (config/sim.yaml is an example)")
    sim.add_argument("--scenario", type=Path, metavar="FILE",
                     help="scenario YAML (default: sim.scenario, else the shipped s_curve)")
    sim.set_defaults(func=_sim)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"crawlerd: configuration refused:\n{exc}", file=sys.stderr)
        return EXIT_CONFIG


if __name__ == "__main__":
    sys.exit(main())
