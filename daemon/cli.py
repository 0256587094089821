"""`crawlerd` command line: the daemon's own commands (`run`, `check-config`, `plot`) and
those other packages register under the `crawlerd.commands` entry point group (the
simulator's `evaluate`, `sim` and `demo`: sim/commands/cli.py). Exit codes:
daemon/exit_codes.py."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from importlib.metadata import entry_points
from pathlib import Path

from daemon import exit_codes
from daemon.config.yamlconf import ConfigError
from daemon.runtime.timebase import add_argument as add_time_dilation
from daemon.runtime.timebase import declare
from daemon.service.logs import setup_logging

COMMAND_GROUP = "crawlerd.commands"  # entry points: callables that add a subparser


def _run(args: argparse.Namespace) -> int:
    from daemon.config.paths import resolve_config_path
    from daemon.config.schema import load_config
    from daemon.config.trajectory_file import load_trajectory
    from daemon.reload.sighup import Reloader
    from daemon.service.daemon import Daemon, StartError
    from daemon.service.notify import SdNotify
    from daemon.service.systemd import serve
    from daemon.telemetry.writer import open_telemetry

    setup_logging()
    config = load_config(args.config)
    world = args.timebase
    declare(world, config.can.interface, config.can.channel, "can",
            logging.getLogger("crawlerd"))
    trajectory = load_trajectory(resolve_config_path(config.trajectory.scenario, args.config))
    t = config.telemetry
    telemetry = open_telemetry(t, resolve_config_path(t.path, args.config) if t.path else None,
                               resolve_config_path(t.can_log, args.config) if t.can_log else None,
                               config.can.bus_kwargs(), world)
    daemon = Daemon(config, trajectory, world.clock, telemetry=telemetry,
                    config_dir=args.config.parent, sleep=world.sleep)
    notify = SdNotify()  # a no-op unless systemd set $NOTIFY_SOCKET
    try:
        serve(daemon, notify, args.duration and world.real_s(args.duration), world=world,
              reloader=Reloader(args.config, config, daemon.tuning))
    except StartError as exc:
        logging.getLogger("crawlerd").error("%s", exc)
        return exit_codes.UNAVAILABLE
    finally:
        daemon.close()
        notify.close()
    if args.json:
        args.json.write_text(json.dumps(daemon.summary(), indent=2) + "\n")
    return exit_codes.FAILED if daemon.failure else exit_codes.OK


def _check_config(args: argparse.Namespace) -> int:
    import yaml

    from daemon.config.paths import resolve_config_path
    from daemon.config.schema import DynamicsGains, load_config
    from daemon.config.trajectory_file import load_trajectory
    from daemon.reload.rules import live_keys
    from daemon.service.figures import derived_figures

    config = load_config(args.config)
    trajectory = load_trajectory(resolve_config_path(config.trajectory.scenario, args.config))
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
    print("# live (SIGHUP applies them while the vehicle drives; every other key is locked "
          "until a restart):")
    for line in live_keys(config):
        print(f"#   {line}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from daemon.telemetry.plot import plot_telemetry
    from daemon.telemetry.reader import TelemetryLogError, read_log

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
        epilog=exit_codes.EPILOG)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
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
    add_time_dilation(run)
    run.add_argument("--json", type=Path, metavar="FILE",
                     help="write loop statistics, frame counters and start_s (when tracking "
                          "began, on time.monotonic divided by the time dilation) here")
    run.set_defaults(func=_run)
    check = sub.add_parser(
        "check-config", help="validate a config and print it resolved, with derived figures",
        description="Validate FILE (and the scenario it names), print the resolved config and "
                    "what a tuner wants from it: the law's time constant, damping and natural "
                    "frequency at the nominal speed, the CAN bus load at the loop rate, the "
                    "loop period; and its live keys (a reload applies them), with why. Exit 78 "
                    "with the file, line and key if it is refused.")
    check.add_argument("config", type=Path, metavar="FILE")
    check.set_defaults(func=_check_config)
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
    for command in sorted(entry_points(group=COMMAND_GROUP), key=lambda ep: ep.name):
        command.load()(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"crawlerd: configuration refused:\n{exc}", file=sys.stderr)
        return exit_codes.CONFIG


if __name__ == "__main__":
    sys.exit(main())
