"""Figures a tuner wants from a config, derived without running anything: the law's
dynamics at the nominal speed, the CAN bus load the loop will cause, the loop's time budget,
the telemetry's disk use."""

from __future__ import annotations

from daemon.config.schema import CrawlerdConfig
from daemon.telemetry.writer import TYPICAL_ROW_BYTES
from drivers.can.load import Traffic, load_pct

#: CanopenTrackDrives' statusword (TPDO2) inhibit time: the most often it can come.
STATUS_INHIBIT_S = 0.01


def planned_traffic(config: CrawlerdConfig) -> list[Traffic]:
    """Every frame the daemon and the two drives put on the bus per second, at worst."""
    rate = config.loop.rate_hz
    hb = config.drives.heartbeat
    return [
        Traffic("SYNC", rate, 0),
        Traffic("RPDO1 controlword + target velocity (2 drives)", 2 * rate, 6),
        Traffic("TPDO1 velocity + position actual (2 drives)", 2 * rate, 8),
        Traffic("TPDO2 statusword (2 drives, at most)", 2 / STATUS_INHIBIT_S, 2),
        Traffic("daemon heartbeat", 1 / hb.producer_period_s, 1),
        Traffic("drive heartbeats (2 drives)", 2 / hb.drive_period_s, 1),
    ]


def derived_figures(config: CrawlerdConfig, nominal_speed_mps: float) -> dict[str, object]:
    gains = config.controller.gains.resolve()
    tau, damping, wn = gains.dynamics(nominal_speed_mps)
    return {
        "nominal_speed_mps": nominal_speed_mps,
        "gains_kx_ky_ktheta": (gains.kx, gains.ky, gains.ktheta),
        "along_track_time_constant_s": round(tau, 4),
        "damping": round(damping, 4),
        "natural_frequency_radps": round(wn, 4),
        **feed_forward_figures(config, nominal_speed_mps),
        "can_bus_load_pct": round(load_pct(planned_traffic(config), config.can.bitrate), 2),
        "loop_period_us": round(config.loop.period_s * 1e6, 1),
        **telemetry_figures(config),
    }


def feed_forward_figures(config: CrawlerdConfig, nominal_speed_mps: float) -> dict[str, object]:
    """`proposed-ff`'s designed gains and their dynamics at its design speed and at the
    nominal speed (daemon/core/law_ff.py)."""
    design = config.controller.proposed_ff
    gains = design.resolve().gains
    out: dict[str, object] = {
        "proposed_ff_gains_kx_ky_ktheta": tuple(round(g, 4) for g in (
            gains.kx, gains.ky, gains.ktheta))}
    for label, speed in (("design", design.nominal_speed_mps), ("nominal", nominal_speed_mps)):
        tau, damping, wn = gains.dynamics(speed)
        out[f"proposed_ff_at_{label}_speed"] = {
            "speed_mps": speed, "time_constant_s": round(tau, 4), "damping": round(damping, 4),
            "natural_frequency_radps": round(wn, 4)}
    return out


def telemetry_figures(config: CrawlerdConfig) -> dict[str, object]:
    """The CSV's write rate, how far back the kept files reach, how long a stalled disk is
    ridden out before rows are dropped."""
    t = config.telemetry
    rows_per_s = config.loop.rate_hz / t.every_n_cycles
    mb_per_s = rows_per_s * TYPICAL_ROW_BYTES / 1e6
    return {
        "telemetry_mb_per_s": round(mb_per_s, 3),
        "telemetry_history_min": round(t.files_kept * t.max_file_mb / mb_per_s / 60, 1),
        "telemetry_buffer_s": round(t.buffer_rows / rows_per_s, 2),
    }
