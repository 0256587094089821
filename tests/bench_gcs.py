"""The loop with a ground station attached against the same run without (issue 14 target):
`crawlerd demo` on the 60 s figure-eight for `--seconds`, once with the `gcs:` link on
127.0.0.1 and a scripted GCS (MAVSDK's ids) that asks for 10 Hz telemetry, downloads the
parameter list and uploads a 1,000-item mission during tracking, once without; then again
in the other order. Prints the loop figures side by side and `gcs_loop_jitter_ratio` (period
jitter p99 with / without, the worse of the two pairs).

    .venv/bin/python -m tests.bench_gcs --seconds 25
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from daemon.config.schema import CrawlerdConfig, load_config
from sim.commands.demo import run_demo
from tests.bench import sixty_second_config


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one_run(config: CrawlerdConfig, path: Path, folder: Path, seconds: float,
            with_gcs: bool) -> dict[str, object]:
    """One demo; with the GCS link, the scripted GCS as its own process (a ground station
    is another machine: its parsing must not share the daemon's GIL)."""
    client = None
    if with_gcs:
        port = free_udp_port()
        config = config.model_copy(update={"gcs": config.gcs.model_copy(
            update={"connection": f"udpin:127.0.0.1:{port}"})})
        client = subprocess.Popen(
            [sys.executable, "-m", "tests.bench_gcs_client", str(port),
             str(config.mavlink.origin_lat_deg or 0.0), str(config.mavlink.origin_lon_deg or 0.0),
             str(seconds + 60)], stdout=subprocess.PIPE, text=True)
        assert client.stdout is not None and client.stdout.readline().strip() == "ready"
    try:
        s = run_demo(config, path, seconds, None, folder, quiet=True)
    finally:
        if client is not None:
            client.terminate()
    out: dict[str, object] = {k: s[k] for k in ("period_jitter_p99_us", "cycle_compute_p99_us",
                                                "deadline_misses", "cycles",
                                                "rms_position_error_m")}
    out.update({k: v for k, v in s.items() if k.startswith("gcs_")})
    if client is not None:
        text, _ = client.communicate(timeout=10)
        out.update(json.loads(text.strip().splitlines()[-1]))
    return out


def loop_hook_ns(n: int = 1_000_000) -> float:
    """What a GCS costs the loop thread per cycle: the record reference stored for the GCS
    thread and the cycle-end flag tested (daemon/service/daemon.py each_cycle)."""
    from daemon.gcs.runner import Boundary

    class Holder:
        last_record: object = None

    holder, boundary, record = Holder(), Boundary(), object()
    start = time.perf_counter()
    for _ in range(n):
        holder.last_record = record
        boundary.notify()
    return round((time.perf_counter() - start) / n * 1e9, 1)


def compare(seconds: float) -> dict[str, object]:
    """Four runs, without / with / with / without the GCS: `gcs_loop_jitter_ratio` is the
    worse pair's period jitter p99 with over without."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = sixty_second_config(folder)
        config = load_config(path)
        runs = [one_run(config, path, folder, seconds, with_gcs)
                for with_gcs in (False, True, True, False)]
    pairs = [(runs[1], runs[0]), (runs[2], runs[3])]
    ratio = max(w["period_jitter_p99_us"] / max(n["period_jitter_p99_us"], 1e-9)
                for w, n in pairs)
    return {"gcs_loop_jitter_ratio": round(ratio, 3), "gcs_loop_hook_ns": loop_hook_ns(),
            "gcs_runs": runs}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=25.0)
    args = parser.parse_args()
    print(json.dumps(compare(args.seconds), indent=2))


if __name__ == "__main__":
    main()
