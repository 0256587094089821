"""The simulator's commands, registered into `crawlerd`'s command line through the
`crawlerd.commands` entry point group (pyproject.toml), so the daemon's CLI never imports
the simulator: `evaluate` (lockstep runs offline), `sim` (the simulated vehicle as its own
process) and `demo` (daemon and simulated vehicle together in real time)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from daemon.config.yamlconf import ConfigError
from daemon.core.controllers import CONTROLLER_NAMES
from daemon.estimation.interface import ESTIMATORS
from daemon.runtime.timebase import add_argument as add_time_dilation
from daemon.runtime.timebase import declare
from daemon.service.logs import setup_logging

log = logging.getLogger("crawlerd.sim")

Subparsers = argparse._SubParsersAction  # what add_subparsers() returns


def with_sensor_setup(scenarios: list, name: str) -> list:
    """The scenarios with a named setup of config/sensors.yaml fitted, each keeping its own
    GNSS outages and noise seed; ConfigError for an unknown name."""
    from sim.scenario.sensors import load_sensor_presets

    try:
        setup = load_sensor_presets().setup(name)
    except KeyError as exc:
        raise ConfigError(f"--sensors {exc.args[0]}") from None
    return [s.with_sensors(setup.model_copy(update={
        "gnss_outages": s.sensors.gnss_outages, "seed": s.sensors.seed})) for s in scenarios]


def _evaluate(args: argparse.Namespace) -> int:
    from sim.commands.evaluate import DEFAULT_CONTROLLERS, evaluate, mission_table, table
    from sim.scenario.files import load_scenario, load_soils, shipped_scenarios

    config = load_config(args.config)
    soils = load_soils()
    paths = args.scenario or shipped_scenarios()
    scenarios = [load_scenario(Path(p), soils) for p in paths]
    if args.sensors is not None:
        scenarios = with_sensor_setup(scenarios, args.sensors)
    controllers = args.controller or list(DEFAULT_CONTROLLERS)
    results = evaluate(scenarios, controllers, config, args.out, show_progress=not args.quiet,
                       state=args.state, estimator=args.estimator)
    print(table(results))
    missions = mission_table(results)
    if missions:
        print(missions)
    print(f"wrote {args.out / 'metrics.json'} and {len(scenarios)} plot(s) in {args.out}")
    return 0


def _sim(args: argparse.Namespace) -> int:
    from sim.commands.sim_config import load_sim_config
    from sim.commands.sim_process import run_sim

    setup_logging()
    section, world = load_sim_config(args.config), args.timebase
    declare(world, section.can.interface, section.can.channel, "sim.can", log)
    return run_sim(section, args.scenario, world.clock, truth_path=args.truth,
                   sleep=world.sleep)


def _demo(args: argparse.Namespace) -> int:
    from sim.commands.demo import run_demo

    setup_logging("WARNING" if args.quiet else "INFO")
    path = args.config or config_dir() / "default.yaml"
    run_demo(load_config(path), path, args.duration, args.json, args.out, args.monitor_bus,
             separate=args.vehicle == "process")
    return 0



def register_evaluate(sub: Subparsers) -> None:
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
                    help="controller to run (repeatable; default: proposed, proposed-ff and "
                         "conventional)")
    ev.add_argument("--config", type=Path, metavar="FILE",
                    help="daemon config: gains, filter, limits (default: config/default.yaml)")
    ev.add_argument("--state", choices=("truth", "estimated"), default="truth",
                    help="what the controller sees: the simulator's truth (default, the "
                         "paper's setting) or an estimate from the simulated sensors")
    ev.add_argument("--estimator", choices=ESTIMATORS,
                    help="with --state estimated: the EKF (filter) or the paper's direct "
                         "method (direct); default: the config's estimator.kind")
    ev.add_argument("--sensors", metavar="SETUP",
                    help="with --state estimated: fit this named sensor setup of "
                         "config/sensors.yaml (rtk, realistic_rtk, cheap_gnss) to every "
                         "scenario instead of its own")
    ev.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(func=_evaluate)


def register_sim(sub: Subparsers) -> None:
    sim = sub.add_parser(
        "sim", help="run the simulated vehicle in real time, as hardware on CAN and MAVLink",
        description="Run the simulated vehicle as its own process: one emulated CiA 402 drive "
                    "per track on the CAN bus of the config's sim: section, GPS/IMU over "
                    "MAVLink, until SIGTERM or SIGINT (exit 0).")
    sim.add_argument("--config", type=Path, required=True, metavar="FILE",
                     help="YAML file with a sim: section (config/sim.yaml is an example)")
    sim.add_argument("--scenario", type=Path, metavar="FILE",
                     help="scenario YAML (default: sim.scenario.files, else the shipped s_curve)")
    sim.add_argument("--truth", type=Path, metavar="FILE",
                     help="write the vehicle's true pose, belt speeds and drive states here "
                          "as CSV, every 10 ms of its clock (time.monotonic)")
    add_time_dilation(sim)
    sim.set_defaults(func=_sim)


def register_demo(sub: Subparsers) -> None:
    demo = sub.add_parser(
        "demo", help="the daemon and the simulated vehicle together, in real time",
        description="Run the daemon against the simulated vehicle, the config's scenario "
                    "in real time: CANopen over a python-can virtual bus (or udp_multicast "
                    "confined to this host, --vehicle process), MAVLink over UDP on "
                    "127.0.0.1; print and write a summary and a plot.")
    demo.add_argument("--config", type=Path, metavar="FILE",
                      help="daemon config (default: config/default.yaml)")
    demo.add_argument("--duration", type=float, metavar="S",
                      help="seconds to run (default: the whole trajectory)")
    demo.add_argument("--json", type=Path, metavar="FILE", help="write the summary here")
    demo.add_argument("--out", type=Path, default=Path("out/demo"), metavar="DIR",
                      help="folder for the plot and telemetry.csv (default: out/demo)")
    demo.add_argument("--quiet", action="store_true", help="warnings and errors only")
    demo.add_argument("--monitor-bus", action="store_true",
                      help="measure bus load and feedback-to-setpoint latency on the wire")
    demo.add_argument("--vehicle", choices=("thread", "process"), default="thread",
                      help="the simulated vehicle in a thread of the daemon's process "
                           "(default), or in its own process, CAN over python-can "
                           "udp_multicast confined to this host (the loop keeps its "
                           "interpreter, and pays about 0.2 ms a cycle for the sockets)")
    demo.set_defaults(func=_demo)
