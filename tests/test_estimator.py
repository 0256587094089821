"""The EKF on the simulator: consistency, convergence, outliers, latency, dead reckoning.

Each test drives the track–soil plant open-loop once (module fixtures), then replays the
estimator on one or more sensor draws of that drive, so the plant is not re-simulated per
seed. The turning drive changes curvature and sign, as the scenarios do.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.stats import chi2

from daemon.config.schema import load_config
from daemon.estimation.ekf import SG
from drivers.ports.samples import CrawlerSetpoint, GnssFix, ImuSample, Pose
from sim.lockstep.estimated import SensorFrame, initial_guess, make_estimator, record_truth, sense
from sim.scenario.files import load_scenario, shipped_scenarios
from tests.bench_estimator import turning_setpoints

CONFIG = load_config()
SCENARIO = load_scenario(shipped_scenarios()[0])


@pytest.fixture(scope="module")
def turning_truth():
    return record_truth(SCENARIO, turning_setpoints, 30.0)


def replay(frames: list[SensorFrame], seed: int = 0, each: Callable | None = None,
           config=CONFIG) -> tuple[np.ndarray, object]:
    """Run the filter over a stream; per cycle |p̂ − p| (and `each(frame, estimate)`)."""
    est = make_estimator("filter", SCENARIO, config, 0.0,
                         initial_guess(frames[0].truth.pose, config,
                                       np.random.default_rng(100 + seed)))
    errors = []
    for f in frames:
        e = est.step(f.t_s, f.track, f.imu, f.fix)
        p = f.truth.pose
        errors.append(math.hypot(e.pose.x_m - p.x_m, e.pose.y_m - p.y_m))
        if each is not None:
            each(f, e)
    return np.asarray(errors), est


def draw(truth, seed: int = 0, **changes) -> list[SensorFrame]:
    return sense(truth, SCENARIO.sensors.model_copy(update={"seed": seed, **changes}))


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a * a)))


def test_pose_nees_is_within_its_chi2_bounds(turning_truth) -> None:
    """Monte Carlo over sensor draws: the mean of eᵀP⁻¹e over (x, y, θ), sampled once a
    second, lies in the two-sided 99 % band of χ²(3n)/n. Each draw's gyro scale error comes
    from the filter's prior, as its bias does: a world whose scale is exact is not the
    filter's model, and there the mean fell below the band (2.36 at σ 0.5 %)."""
    truth = turning_truth[:12_000]
    nees: list[float] = []

    def sample(f: SensorFrame, e) -> None:
        if f.imu is not None and f.t_s >= 1.0 and round(f.t_s * 1000) % 1000 == 0:
            p = f.truth.pose
            err = np.array([e.pose.x_m - p.x_m, e.pose.y_m - p.y_m,
                            e.pose.theta_rad - p.theta_rad])
            nees.append(float(err @ np.linalg.solve(e.pose_covariance, err)))

    sigma = CONFIG.estimator.filter.initial_gyro_scale_sigma
    for seed in range(12):  # the gyro's scale error drawn from the filter's prior, as its bias
        scale = float(np.random.default_rng(200 + seed).normal(0.0, sigma))
        imu = SCENARIO.sensors.imu.model_copy(update={"gyro_scale_factor_error": scale})
        replay(draw(truth, seed, imu=imu), seed, sample)
    n = len(nees)
    low, high = chi2.ppf([0.005, 0.995], 3 * n) / n
    assert n == 12 * 11
    assert low <= np.mean(nees) <= high


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_virtual_model_converges_within_5_s_of_turning(seed: int) -> None:
    """From T̄ = T, x_ō = y_ō = 0: a straight run-in, then a steady turn of radius ≈ 0.8 m;
    in the 5th second of the turn T̄ is within 2 % and (x_ō, y_ō) within 1.5 cm."""
    turn_at = 2.0

    def setpoints(t: float) -> CrawlerSetpoint:
        if t >= turn_at:
            return CrawlerSetpoint(left_mps=0.2, right_mps=0.4)
        return CrawlerSetpoint(left_mps=0.3, right_mps=0.3)

    truth = record_truth(SCENARIO, setpoints, turn_at + 5.0)
    errors, initial = [], []

    def sample(f: SensorFrame, e) -> None:
        m, true = e.model, f.truth.model
        if true is None or f.t_s < turn_at:
            return
        err = (abs(m.x_m - true.x_m), abs(m.y_m - true.y_m),
               abs(m.tread_m - true.tread_m) / true.tread_m)
        (initial if f.t_s < turn_at + 0.004 else errors).append(err)
        if f.t_s < turn_at + 4.0:
            errors.clear()

    replay(draw(truth, seed), seed, sample)
    x_err, y_err, tread_err = np.max(errors, axis=0)
    assert np.max(initial, axis=0)[2] > 0.3  # it did start from the wrong tread
    assert tread_err <= 0.02
    assert x_err <= 0.015
    assert y_err <= 0.015


def test_a_5_m_gnss_jump_is_rejected_and_counted(turning_truth) -> None:
    frames = draw(turning_truth[:10_000])
    clean_errors, clean = replay(frames)
    jumped = list(frames)
    k = next(i for i, f in enumerate(frames) if f.fix is not None and f.t_s > 6.0)
    bad = dataclasses.replace(frames[k].fix, east_m=frames[k].fix.east_m + 5.0)
    jumped[k] = dataclasses.replace(frames[k], fix=bad)
    errors, est = replay(jumped)
    assert est.gnss_rejected == clean.gnss_rejected + 1
    after = slice(round(frames[k].t_s * 1000), None)
    assert np.max(errors[after]) < max(0.05, np.max(clean_errors[after]) + 0.01)


def test_a_gnss_solution_that_moves_for_good_is_followed(turning_truth) -> None:
    """Not an outlier when it persists: after max_consecutive_rejections the filter
    re-anchors on the new solution instead of rejecting it forever."""
    frames = draw(turning_truth[:10_000])
    shifted = [dataclasses.replace(f, fix=dataclasses.replace(f.fix, east_m=f.fix.east_m + 5.0))
               if f.fix is not None and f.fix.t_s > 5.0 else f for f in frames]
    _, est = replay(shifted)
    assert est.gnss_resets == 1
    assert est.gnss_rejected == CONFIG.estimator.filter.max_consecutive_rejections
    assert abs(est.x[0] - (frames[-1].truth.pose.x_m + 5.0)) < 0.05


def _moved(frames: list[SensorFrame], arrival: Callable[[SensorFrame], float],
           stamp: Callable[[GnssFix, float], GnssFix]) -> list[SensorFrame]:
    """The same fixes delivered at other cycles (and possibly stamped otherwise)."""
    fixes = [(round(arrival(f) * 1000), f.fix) for f in frames if f.fix is not None]
    by_cycle = {k: stamp(fix, k / 1000) for k, fix in fixes}
    return [dataclasses.replace(f, fix=by_cycle.get(round(f.t_s * 1000))) for f in frames]


def test_a_100_ms_late_fix_improves_the_estimate_and_is_not_mistaken_for_now(
        turning_truth) -> None:
    """Fixes arrive 100 ms after their time of validity. Used at that time they do about as
    well as fixes with no latency and better than none (dead reckoning from 2 s); stamped
    with their arrival time instead (the naive use) they are much worse. RMS position
    error over 3…15 s, averaged over four sensor draws."""
    truth = turning_truth[:15_000]
    scores = []
    for seed in range(4):
        late = draw(truth, seed)
        assert all(abs(f.t_s - f.fix.t_s - 0.1) < 1e-6 for f in late if f.fix is not None)
        on_time = _moved(late, lambda f: f.fix.t_s, lambda fix, t: fix)
        naive = _moved(late, lambda f: f.t_s, lambda fix, t: dataclasses.replace(fix, t_s=t))
        without = [dataclasses.replace(f, fix=None) if f.t_s > 2.0 else f for f in late]
        scores.append([rms(replay(s, seed)[0][3000:]) for s in (late, on_time, naive, without)])
    e_late, e_on_time, e_naive, e_none = np.mean(scores, axis=0)
    assert e_late < 0.8 * e_none
    assert e_late < 0.5 * e_naive
    assert e_late <= 1.1 * e_on_time


def test_fixes_as_late_as_their_period_still_help(turning_truth) -> None:
    """10 Hz fixes, 100 ms late: each arrives when the next one is taken. Twice the fixes
    must give a better estimate than 5 Hz, not a filter that double-counts them."""
    truth = turning_truth[:12_000]
    scores = {}
    for rate in (5.0, 10.0):
        gnss = SCENARIO.sensors.gnss.model_copy(update={"rate_hz": rate})
        scores[rate] = np.mean([rms(replay(draw(truth, seed, gnss=gnss), seed)[0][3000:])
                                for seed in range(3)])
    assert scores[10.0] < scores[5.0]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dead_reckoning_through_a_10_s_outage_drifts_under_1_percent(turning_truth,
                                                                     seed: int) -> None:
    """After 18 s of aided driving, fixes stop for 10 s; the estimate's position error
    grows by less than 1 % of the distance driven meanwhile (Pentzer et al. 2014: ~1 %)."""
    start, end = 18.0, 28.0
    frames = draw(turning_truth, seed, gnss_outages=((start, end),))
    assert not [f for f in frames if f.fix is not None and start <= f.fix.t_s <= end]
    marks = {}

    def sample(f: SensorFrame, e) -> None:
        for name, t in (("start", start), ("end", end)):
            if name not in marks and f.t_s >= t:
                p = f.truth.pose
                marks[name] = (e.pose.x_m - p.x_m, e.pose.y_m - p.y_m)

    replay(frames, seed, sample)
    path = [f.truth.pose for f in frames if start <= f.t_s <= end]
    distance = sum(math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) for a, b in itertools.pairwise(path))
    (sx, sy), (ex, ey) = marks["start"], marks["end"]
    assert distance > 3.5
    assert math.hypot(ex - sx, ey - sy) <= 0.01 * distance


def test_outputs_stay_finite_and_inside_the_practical_limits(turning_truth) -> None:
    limits_seen = []

    def sample(f: SensorFrame, e) -> None:
        m = e.model
        limits_seen.append(((2 * m.x_m / 0.55) ** 2 + (2 * m.y_m / 0.34) ** 2,
                            m.tread_m / 0.34))

    frames = draw(turning_truth[:5000], gnss=SCENARIO.sensors.gnss.model_copy(
        update={"sigma_m": 1.5, "rate_hz": 1.0}))
    errors, _ = replay(frames, each=sample)
    ellipse, tread_ratio = np.asarray(limits_seen).T
    assert np.all(np.isfinite(errors))
    assert np.all(ellipse <= 1.0 + 1e-9)
    assert np.all((tread_ratio >= 0.5 - 1e-9) & (tread_ratio <= 4.0 + 1e-9))


def test_the_estimator_starts_where_it_is_told() -> None:
    est = make_estimator("filter", SCENARIO, CONFIG, 0.0, Pose(x_m=1.0, y_m=2.0, theta_rad=0.5))
    assert (est.x[0], est.x[1], est.x[2]) == (1.0, 2.0, 0.5)
    assert est.model.tread_m == pytest.approx(SCENARIO.vehicle.tread_m)


def _real_time(frames: list[SensorFrame], seed: int = 0) -> list[SensorFrame]:
    """The stream as the daemon's loop hands it over (daemon/runtime/loop.py on the virtual bus and
    UDP, measured in `crawlerd demo`): the drive sample of cycle k answers the SYNC of cycle
    k − 1 and carries that time, but the drive emulator latched it up to a period later;
    3 % of cycles have none and get the previous sample again; each IMU sample arrives
    1–4 ms after its time of validity, and of several arriving in one cycle the loop keeps
    the last. Frames keep the truth of their cycle."""
    rng = np.random.default_rng(seed)
    arrival: dict[int, ImuSample] = {}
    for k, f in enumerate(frames):
        if f.imu is not None:
            arrival[k + int(rng.integers(1, 5))] = f.imu
    out, track = [], frames[0].track
    for k, f in enumerate(frames):
        if k > 0 and rng.random() >= 0.03:
            latched = frames[k - 1 + int(rng.integers(0, 2))].track
            track = dataclasses.replace(latched, t_s=frames[k - 1].t_s)
        out.append(dataclasses.replace(f, track=track, imu=arrival.get(k)))
    return out


def test_real_time_delivery_of_the_samples_does_not_derail_the_filter(turning_truth) -> None:
    """Fed the same draw as the real-time loop delivers it (late IMU, stale and off-label drive
    samples), the filter tracks as well as in lockstep: RMS position error over 3…20 s
    within 1.5 times lockstep's, and the gyro does not keep blowing up the slip variance."""
    frames = draw(turning_truth[:20_000])
    errors, lockstep = replay(frames)
    rt_errors, rt = replay(_real_time(frames))
    assert rms(rt_errors[3000:]) <= 1.5 * rms(errors[3000:])
    assert rt.gyro_inflations <= lockstep.gyro_inflations + 10


def test_fixes_are_fused_when_every_cycle_has_a_gyro_sample(turning_truth) -> None:
    """A 200 Hz loop with a 200 Hz IMU: every cycle carries a gyro sample, and every fix
    must still be fused (it was not: fixes waited for a cycle without one). They bound the
    error as at the shipped 1 kHz loop."""
    rate = 200.0
    config = CONFIG.model_copy(update={"loop": CONFIG.loop.model_copy(update={"rate_hz": rate})})
    imu = SCENARIO.sensors.imu.model_copy(update={"rate_hz": rate})
    frames = sense(turning_truth[:20_000:5], SCENARIO.sensors.model_copy(update={"imu": imu}),
                   period_s=1 / rate)
    assert all(f.imu is not None for f in frames[1:])
    est = make_estimator("filter", SCENARIO, config, 0.0, frames[0].truth.pose)
    errors = []
    for f in frames:
        e = est.step(f.t_s, f.track, f.imu, f.fix)
        errors.append(math.hypot(e.pose.x_m - f.truth.pose.x_m, e.pose.y_m - f.truth.pose.y_m))
    assert est.gnss_accepted == sum(f.fix is not None for f in frames)
    shipped = replay(draw(turning_truth[:20_000]))[0]
    assert rms(np.asarray(errors[600:])) <= 1.5 * rms(shipped[3000:])


def _imu_fault(frames: list[SensorFrame], t0: float, duration: float, kind: str
               ) -> list[SensorFrame]:
    """The IMU frozen (its first output held, with fresh times, as sim/hardware/simulated.py freezes
    it) or silent from t0 for `duration`."""
    held = None
    out = []
    for f in frames:
        if f.imu is not None and t0 <= f.t_s < t0 + duration:
            held = held or f.imu
            f = dataclasses.replace(f, imu=None if kind == "lost" else
                                    dataclasses.replace(held, t_s=f.imu.t_s))
        out.append(f)
    return out


@pytest.mark.parametrize("kind", ["frozen", "lost"])
def test_a_frozen_or_lost_imu_mid_turn_costs_no_fix(turning_truth, kind: str) -> None:
    """3 s without a live gyro while the turn reverses (the supervisor's degraded time): the
    fixes go on being fused, so the vehicle is not stopped for a GNSS jump afterwards. Before,
    the held rate was fused and the first sample after the gap compared with 3 s of motion:
    4–6 fixes were rejected here in the 3 s after (over the whole 30 s drive 64–73, and the
    error reached 0.35–0.66 m)."""
    frames = draw(turning_truth[:14_000])
    clean_errors, clean = replay(frames)
    errors, est = replay(_imu_fault(frames, 8.0, 3.0, kind))
    assert est.gnss_rejected == clean.gnss_rejected
    assert np.max(errors[8000:]) < np.max(clean_errors[8000:]) + 0.01


def _with_filter(**changes):
    """CONFIG with these estimator.filter settings."""
    f = CONFIG.estimator.filter.model_copy(update=changes)
    return CONFIG.model_copy(update={"estimator": CONFIG.estimator.model_copy(
        update={"filter": f})})


def _heading_error(f: SensorFrame, e) -> float:
    return math.remainder(e.pose.theta_rad - f.truth.pose.theta_rad, math.tau)


def _tread_error(f: SensorFrame, e) -> float | None:
    true = f.truth.model
    return None if true is None else (e.model.tread_m - true.tread_m) / true.tread_m


def test_a_track_spinning_on_stones_turns_neither_the_heading_nor_the_model(turning_truth):
    """A stone every 5 m of belt travel, a 2 cm spin over 0.2 s each (the `realistic_rtk`
    encoders): the heading comes from the gyro while gyro and belts disagree briefly, so the
    heading stays within 2° and T̄ within 5 % (p95 after 10 s). With the window at 0, each
    spin is taken for a new slip: the heading went 11° off and T̄ 160 %."""
    stony = SCENARIO.sensors.encoders.model_copy(update={
        "stone_rate_per_m": 0.2, "stone_slip_m": 0.02, "stone_duration_s": 0.2})
    frames = draw(turning_truth, encoders=stony)
    figures = {}
    for window in (CONFIG.estimator.filter.track_spin_max_s, 0.0):
        heading, tread = [], []

        def each(f, e, heading=heading, tread=tread):
            heading.append(abs(_heading_error(f, e)))
            if f.t_s > 10.0 and (r := _tread_error(f, e)) is not None:
                tread.append(abs(r))

        _, est = replay(frames, each=each, config=_with_filter(track_spin_max_s=window))
        figures[window] = (math.degrees(max(heading)), float(np.percentile(tread, 95)),
                           est.gyro_spins)
    (heading_deg, tread_p95, spins), (off_heading, off_tread, _) = figures.values()
    assert spins > 0
    assert heading_deg <= 2.0 and tread_p95 <= 0.05, figures
    assert off_heading > 2.0 and off_tread > 0.05, figures  # the stones do bite without it


def test_a_track_spinning_on_a_stone_does_not_move_the_estimate_along_the_track(monkeypatch):
    """The belt that spins counts travel the ground did not see: dead reckoning on a curve
    (0.35/0.45 m/s, 12 s, no fixes), three sensor draws with a stone every 5 m (2 cm spins)
    against the same draws without stones. With that travel taken off, the stones move the
    end position by 1.2 cm in all (0.73, 0.21, 0.25); with the heading rule alone by 8.7 cm
    (2.96, 3.30, 2.47)."""
    from daemon.estimation import ekf

    def end(frames: list[SensorFrame]) -> Pose:
        last = []
        replay([dataclasses.replace(f, fix=None) for f in frames],
               each=lambda _f, e: last.append(e.pose))
        return last[-1]

    truth = record_truth(SCENARIO, lambda t: CrawlerSetpoint(left_mps=0.35, right_mps=0.45),
                         12.0)
    stony = SCENARIO.sensors.encoders.model_copy(update={
        "stone_rate_per_m": 0.2, "stone_slip_m": 0.02, "stone_duration_s": 0.2})
    moved = {True: 0.0, False: 0.0}
    kept = ekf.VirtualModelFilter._untravel
    for seed in (0, 1, 3):
        clean = end(draw(truth, seed))
        for rule in (True, False):
            monkeypatch.setattr(ekf.VirtualModelFilter, "_untravel",
                                kept if rule else lambda _self, _dth: None)
            p = end(draw(truth, seed, encoders=stony))
            moved[rule] += math.hypot(p.x_m - clean.x_m, p.y_m - clean.y_m)
    assert moved[False] > 0.05, moved  # the stones do move a dead reckoning
    assert moved[True] < 0.3 * moved[False], moved


def _float_spell(frames: list[SensorFrame], start_s: float, end_s: float,
                 offset_m: tuple[float, float], said: bool = True) -> list[SensorFrame]:
    """An RTK receiver (fix type 6) in float (5) for fixes valid in [start_s, end_s): each
    carries `offset_m` and reports σ = 6 cm, as `realistic_rtk`'s float does (20 cm true).
    `said=False`: the receiver does not say so (every fix type 3, as before fix types)."""
    out = []
    for f in frames:
        fix = f.fix
        if fix is not None:
            floating = start_s <= fix.t_s < end_s
            fix_type = (5 if floating else 6) if said else 3
            if floating:
                fix = dataclasses.replace(fix, east_m=fix.east_m + offset_m[0],
                                          north_m=fix.north_m + offset_m[1], sigma_m=0.06)
            f = dataclasses.replace(f, fix=dataclasses.replace(fix, fix_type=fix_type))
        out.append(f)
    return out


def test_an_rtk_float_spell_does_not_drag_the_estimate_onto_its_offset(turning_truth):
    """Fixed, then 8 s of float 32 cm off reporting 6 cm, then fixed again: told the fix
    types, the filter re-anchors the float's frame on its estimate and the position error
    stays within 4 cm (2.6 cm without the spell) with no re-anchor of the state. Not told
    (the fixes as they reached it before fix types), the step is gated, then re-anchored
    on: the estimate sat on the offset (30 cm) until the fixes came back."""
    clean = draw(turning_truth[:24_000])
    figures = {}
    for said in (True, False):
        errors, est = replay(_float_spell(clean, 8.0, 16.0, (0.25, -0.2), said))
        figures[said] = (float(np.max(errors[8000:])), est.gnss_resets, est.gnss_downgraded)
    (worst, resets, downgraded), (old_worst, _, old_downgraded) = figures.values()
    assert downgraded >= 35 and old_downgraded == 0, figures  # 8 s of 5 Hz float, all seen
    assert worst <= 0.04 and resets == 0, figures
    assert old_worst > 0.15, figures  # the float does bite without the rule


MEMS_SCALE_SIGMA = 0.005  # config/vehicle.example.yaml's: the default (0) takes the scale as exact


def test_a_gyro_2_percent_off_in_scale_bends_neither_the_heading_nor_the_tread(turning_truth):
    """The gyro reads (1 + s) ω + b_g with s = 2 % (MEMS parts are 0.5–2 % off): with the
    scale state s_g the fixes' heading over the turns separates it from a = 1/T̄, so after
    10 s the heading is within 0.7° RMS, T̄ within 0.8 % on average and s_g within 0.8 % of
    s (0.55°, −0.5 %, 1.4 % measured). With its prior at 0 (z = a Δ̄ + b_g, as before), a
    learnt a(1 + s): T̄ sat 1.8 % short, the belts' heading turned 2 % too fast and the
    heading was 0.9° RMS off."""
    imu = SCENARIO.sensors.imu.model_copy(update={"gyro_scale_factor_error": 0.02})
    frames = draw(turning_truth[:24_000], imu=imu)
    figures = {}
    for sigma in (MEMS_SCALE_SIGMA, 0.0):
        heading, tread = [], []

        def each(f, e, heading=heading, tread=tread):
            if f.t_s > 10.0:
                heading.append(_heading_error(f, e))
                if (r := _tread_error(f, e)) is not None:
                    tread.append(r)

        _, est = replay(frames, each=each, config=_with_filter(initial_gyro_scale_sigma=sigma))
        figures[sigma] = (math.degrees(rms(np.asarray(heading))), float(np.mean(tread)),
                          est.x[SG])
    (heading_deg, tread_bias, scale), (old_heading, old_tread, _) = figures.values()
    assert heading_deg <= 0.7 and abs(tread_bias) <= 0.008, figures
    assert abs(scale - 0.02) <= 0.008, figures
    assert old_heading > 0.8 and abs(old_tread) > 0.015, figures  # the scale does bite without
