"""`crawlerd` command line. Exit codes: 0 ok, 1 the job ran and failed, 2 bad usage,
65/66 (EX_DATAERR/EX_NOINPUT) `plot` got a garbled/missing log, 78 (EX_CONFIG) a
configuration or scenario file was refused."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from daemon.controllers import CONTROLLER_NAMES
from daemon.estimate import ESTIMATORS
from daemon.logs import setup_logging
from daemon.yamlconf import ConfigError

EXIT_FAILED = 1
EXIT_UNAVAILABLE = 69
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
    from sim.service import run_sim
    from sim.sim_config import load_sim_config

    setup_logging()
    return run_sim(load_sim_config(args.config), args.scenario, truth_path=args.truth)


def _run(args: argparse.Namespace) -> int:
    from daemon.config import load_config
    from daemon.notify import SdNotify
    from daemon.reloader import Reloader
    from daemon.service import Daemon, StartError, resolve_scenario_path
    from daemon.supervise import serve
    from daemon.telemetry import open_telemetry, resolve_path
    from sim.scenario import load_scenario

    setup_logging()
    config = load_config(args.config)
    trajectory = load_scenario(resolve_scenario_path(config, args.config)).trajectory
    t = config.telemetry
    telemetry = open_telemetry(t, resolve_path(t.path, args.config) if t.path else None,
                               resolve_path(t.can_log, args.config) if t.can_log else None,
                               config.can.bus_kwargs())
    daemon = Daemon(config, trajectory, telemetry=telemetry)
    notify = SdNotify()  # a no-op unless systemd set $NOTIFY_SOCKET
    try:
        serve(daemon, notify, args.duration,
              reloader=Reloader(args.config, config, daemon.tuning))
    except StartError as exc:
        logging.getLogger("crawlerd").error("%s", exc)
        return EXIT_UNAVAILABLE
    finally:
        daemon.close()
        notify.close()
    if args.json:
        args.json.write_text(json.dumps(daemon.summary(), indent=2) + "\n")
    return EXIT_FAILED if daemon.failure else 0


def _check_config(args: argparse.Namespace) -> int:
    import yaml

    from daemon.budget import derived_figures
    from daemon.config import DynamicsGains, load_config
    from daemon.service import resolve_scenario_path
    from sim.scenario import load_scenario

    config = load_config(args.config)
    trajectory = load_scenario(resolve_scenario_path(config, args.config)).trajectory
    gains = config.controller.gains
    if isinstance(gains, DynamicsGains):
        speed = gains.nominal_speed_mps
    else:
        span = trajectory.end_s - trajectory.start_s
        speed = sum(trajectory.at(trajectory.start_s + span * i / 100).speed_mps
                    for i in range(101)) / 101
    print(f"# {args.config}: valid")
    print(yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False), end="")
    print("# derived (at the trajectory's mean speed unless the gains name one):")
    for key, value in derived_figures(config, round(speed, 3)).items():
        print(f"#   {key}: {value}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from daemon.config import load_config
    from daemon.demo import run_demo
    from daemon.paths import config_dir

    setup_logging("WARNING" if args.quiet else "INFO")
    path = args.config or config_dir() / "default.yaml"
    run_demo(load_config(path), path, args.duration, args.json, args.out, args.monitor_bus)
    return 0


def _plot(args: argparse.Namespace) -> int:
    from daemon.telemetry_read import TelemetryLogError, read_log
    from sim.plots import plot_telemetry

    try:
        run = read_log(args.log, show_progress=not args.quiet)
    except TelemetryLogError as exc:
        print(f"crawlerd: {exc}", file=sys.stderr)
        return exc.exit_code
    out = args.out or args.log.with_suffix(".png")
    plot_telemetry(run.columns, args.log.stem, out)
    note = (f"; the last of {run.runs_in_files} runs in the files" if run.runs_in_files > 1
            else "")
    print(f"wrote {out}: {len(run)} rows from {len(run.files)} file(s){note}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="crawlerd",
        description="Tracking controller for tracked vehicles: a Kanayama law on a virtual "
                    "wheeled robot whose centre and tread follow the measured slip.",
        epilog="Exit codes: 0 ok, 1 failed, 2 bad usage, 65/66 plot: garbled/missing log, "
               "78 configuration refused.")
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
    sim.add_argument("--truth", type=Path, metavar="FILE",
                     help="write the vehicle's true pose, belt speeds and drive states here "
                          "as CSV, every 10 ms of its clock (time.monotonic)")
    sim.set_defaults(func=_sim)
    run = sub.add_parser(
        "run", help="the daemon: track the configured trajectory on the real drives",
        description="Bring both drives up over CAN (CiA 402), wait for GPS/IMU over MAVLink, "
                    "track the config's trajectory at the loop rate, and on SIGTERM/SIGINT or "
                    "at the trajectory's end ramp to zero and disable the drives (exit 0). "
                    "SIGHUP re-reads the config file: gains, limits and estimator noise change at "
                    "a cycle boundary, a refused file leaves the old settings (README, Live "
                    "tuning). Exit 69 if the drives would not enable or the sensors stayed "
                    "silent.")
    run.add_argument("--config", type=Path, required=True, metavar="FILE",
                     help="vehicle config (config/vehicle.example.yaml, config/hil.yaml)")
    run.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    run.add_argument("--json", type=Path, metavar="FILE",
                     help="write loop statistics, frame counters and start_s (when tracking "
                          "began, on time.monotonic) here")
    run.set_defaults(func=_run)
    check = sub.add_parser(
        "check-config", help="validate a config and print it resolved, with derived figures",
        description="Validate FILE (and the scenario it names), print the resolved config and "
                    "what a tuner wants from it: the law's time constant, damping and natural "
                    "frequency at the nominal speed, the CAN bus load at the loop rate, the "
                    "loop period. Exit 78 with the file, line and key if it is refused.")
    check.add_argument("config", type=Path, metavar="FILE")
    check.set_defaults(func=_check_config)
    demo = sub.add_parser(
        "demo", help="the daemon and the simulated vehicle together, in real time",
        description="Run the daemon against the simulated vehicle in one process: CANopen "
                    "over a python-can virtual bus, MAVLink over UDP on 127.0.0.1, the "
                    "config's scenario in real time; print and write a summary and a plot.")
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
    demo.set_defaults(func=_demo)
    plot = sub.add_parser(
        "plot", help="draw a telemetry log: Figure 6's views and the loop timing, to PNG",
        description="Read the telemetry CSV LOG with its rotated parts (LOG's stem.N.csv, "
                    "oldest first) and draw the last run in them: desired and estimated "
                    "paths, position and heading errors, the virtual model, setpoints vs. "
                    "track speeds, loop lateness and compute time over time and as "
                    "histograms. Exit 66 (EX_NOINPUT) if LOG is missing or unreadable, 65 "
                    "(EX_DATAERR) if it is not a crawlerd telemetry log.")
    plot.add_argument("log", type=Path, metavar="LOG", help="telemetry CSV (e.g. out/demo/"
                      "telemetry.csv, /var/log/crawlerd/telemetry.csv)")
    plot.add_argument("--out", type=Path, metavar="PNG", help="default: LOG with .png")
    plot.add_argument("--quiet", action="store_true", help="no progress bar")
    plot.set_defaults(func=_plot)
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
