"""`proposed-ff` (daemon/core/law_ff.py): α̇ fed forward tracks a kinematic unicycle with an
offset virtual centre exactly; the designed gains are the design; `proposed` is the paper's."""

import itertools
import math

import pytest

from daemon.config.paths import config_dir
from daemon.core.controllers import build_controller
from daemon.core.kinematics import VirtualModel, virtual_centre
from daemon.core.law import Gains
from daemon.core.law_ff import FeedForwardLaw, FeedForwardSettings, alteration_and_rate
from daemon.core.pursuit import PurePursuitSettings
from drivers.ports.geometry import position_error_m
from drivers.ports.samples import Pose
from sim.scenario.files import load_scenario

MODEL = VirtualModel(-0.04, -0.01, 0.55)
PAPER_GAINS = Gains(1.0, 1.0, 0.81)


def unicycle_run(name: str, scenario: str = "s_curve", dt: float = 0.002,
                 gains: Gains = PAPER_GAINS) -> float:
    """The vehicle's virtual centre Ō moves as a unicycle (eq. 5 with T̄, exactly): the
    kinematics the law assumes. Started on the virtual desired pose; the largest |p_o − p_od|."""
    traj = load_scenario(config_dir() / "scenarios" / f"{scenario}.yaml").trajectory
    law = build_controller(name, gains, 0.34, traj, PurePursuitSettings(1.5, 0.3, 0.9, 1.0),
                           feed_forward=FeedForwardSettings(gains)).law
    d = traj.at(traj.start_s)
    alpha, _ = alteration_and_rate(MODEL, d)
    x, y, th = d.x_m, d.y_m, d.theta_rad + alpha
    xo, yo = virtual_centre(x, y, th, MODEL)
    worst = 0.0
    t = traj.start_s
    while t < traj.end_s - dt:
        d = traj.at(t)
        x, y = xo - (math.cos(th) * MODEL.x_m - math.sin(th) * MODEL.y_m), \
            yo - (math.sin(th) * MODEL.x_m + math.cos(th) * MODEL.y_m)
        worst = max(worst, position_error_m(d.x_m, d.y_m, x, y))
        sp, _ = law.command(Pose(x_m=x, y_m=y, theta_rad=th), MODEL, d)
        v, w = (sp.right_mps + sp.left_mps) / 2, (sp.right_mps - sp.left_mps) / MODEL.tread_m
        mid = th + 0.5 * w * dt
        xo += v * math.cos(mid) * dt
        yo += v * math.sin(mid) * dt
        th += w * dt
        t += dt
    return worst


@pytest.mark.parametrize(("scenario", "gains"), [
    ("s_curve", PAPER_GAINS), ("fast_s_curve", PAPER_GAINS), ("figure_eight", None),
    ("tight_turn", None)])
def test_alpha_rate_fed_forward_tracks_the_kinematic_unicycle_to_a_millimetre(scenario, gains):
    """tight_turn's ω falls from 0.375 rad/s to 0 within a waypoint at 0.3 m/s: the first-order
    series (10d, 10') alone left 1.15 mm there, eq. 10e 0.08 mm."""
    from daemon.config.schema import FeedForwardSection

    gains = gains or FeedForwardSection().resolve().gains
    assert unicycle_run("proposed-ff", scenario, gains=gains) <= 1e-3
    # the paper's law leaves α̇ to its feedback: 2.5 mm on s_curve, 7 mm on figure_eight,
    # 4.8 mm on tight_turn
    assert unicycle_run("proposed", scenario, gains=gains) > 2e-3


def designed_law() -> FeedForwardLaw:
    """proposed-ff with the default design's gains."""
    from daemon.config.schema import FeedForwardSection

    return FeedForwardLaw(FeedForwardSettings(FeedForwardSection().resolve().gains))


def law_alterations(model: VirtualModel, scenario: str, dt: float) -> list[tuple]:
    """(desired state, α, ω_ōd) of proposed-ff's cycles along a shipped path."""
    traj = load_scenario(config_dir() / "scenarios" / f"{scenario}.yaml").trajectory
    law = designed_law()
    steps = int((traj.end_s - traj.start_s) / dt)
    return [(d, *law.alteration(model, d))
            for d in (traj.at(traj.start_s + k * dt) for k in range(steps))]


def test_the_heading_offset_keeps_the_virtual_centre_off_sideways_motion():
    """Eq. 10s along tight_turn: the heading rate the law feeds forward is that of its own α
    (α̇ + ω_d = ω_ōd, by differences), and is the rate at which Ō has no sideways velocity
    (x_ō ω_ōd = V_od sin α) where the path's ω̇_d jumps, at its waypoints."""
    dt = 0.001
    cycles = law_alterations(MODEL, "tight_turn", dt)
    worst_rate = worst_slip = 0.0
    for (d0, a0, w0), (d1, a1, w1) in itertools.pairwise(cycles):
        rate = (a1 - a0) / dt + 0.5 * (d0.omega_radps + d1.omega_radps)
        worst_rate = max(worst_rate, abs(rate - 0.5 * (w0 + w1)))
        worst_slip = max(worst_slip, abs(MODEL.x_m * w1 - d1.speed_mps * math.sin(a1)))
    assert worst_rate < 2e-3  # rad/s: the discretisation at 1 ms (4.7e-4 measured)
    assert worst_slip < 1e-12  # m/s: 10s holds by construction
    first_order = [abs(a - alteration_and_rate(MODEL, d)[0]) for d, a, _ in cycles]
    assert max(first_order) > 1e-3  # and that is not eq. 10's α (at the turn's entry)


def test_an_offset_ahead_of_the_centre_takes_the_first_order_series():
    """x_ō > 0: 10s is unstable forward in time, so α is 10' from this cycle's state alone."""
    ahead = VirtualModel(0.04, -0.01, 0.55)
    for d, alpha, omega in law_alterations(ahead, "s_curve", 0.01)[::50]:
        _, rate = alteration_and_rate(ahead, d)
        assert omega == pytest.approx(d.omega_radps + rate, abs=1e-12)
        assert alpha == pytest.approx(math.asin(ahead.x_m * omega / d.speed_mps), abs=1e-12)


def test_alpha_rate_is_the_derivative_of_eq_10():
    traj = load_scenario(config_dir() / "scenarios" / "s_curve.yaml").trajectory
    h = 1e-4
    for t in (3.2, 9.3, 17.1, 24.4):  # between waypoints: ω̇_d jumps at them
        _, rate = alteration_and_rate(MODEL, traj.at(t))
        a1, _ = alteration_and_rate(MODEL, traj.at(t + h))
        am, _ = alteration_and_rate(MODEL, traj.at(t - h))
        assert rate == pytest.approx((a1 - am) / (2 * h), rel=1e-3, abs=1e-7)


def test_designed_gains_have_the_designed_dynamics():
    from daemon.config.schema import FeedForwardSection

    s = FeedForwardSection().resolve()
    tau, zeta, wn = s.gains.dynamics(0.5)
    assert (tau, zeta, wn) == pytest.approx((0.5, 1.0, 1.5))


def test_small_errors_get_kanayamas_law():
    """With the α̇ term and the bound inactive (straight path, small offset) it is eq. 15."""
    from daemon.core.law import VirtualRobotLaw
    from daemon.core.trajectory import DesiredState

    g = Gains(2.0, 5.76, 4.8)
    d = DesiredState(0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
    pose = Pose(x_m=-0.01, y_m=0.002, theta_rad=0.01)
    a, _ = FeedForwardLaw(FeedForwardSettings(g)).command(pose, MODEL, d)
    b, _ = VirtualRobotLaw(g).command(pose, MODEL, d)
    assert a.left_mps == pytest.approx(b.left_mps, abs=2e-6)
    assert a.right_mps == pytest.approx(b.right_mps, abs=2e-6)


def test_check_config_shows_the_designed_gains_and_their_dynamics(capsys):
    from daemon.cli import main

    assert main(["check-config", str(config_dir() / "default.yaml")]) == 0
    out = capsys.readouterr().out
    assert "proposed_ff_gains_kx_ky_ktheta: (2.0, 9.0, 6.0)" in out
    assert ("proposed_ff_at_design_speed: {'speed_mps': 0.5, 'time_constant_s': 0.5, "
            "'damping': 1.0, 'natural_frequency_radps': 1.5}") in out


def test_one_cycle_with_a_non_finite_model_leaves_no_trace_in_the_heading_offset():
    """10e carries α from cycle to cycle: a NaN in it would stay there for good. After one
    cycle with a NaN x_ō, the next cycle's α is the one a fresh start takes (eq. 10's α*)."""
    traj = load_scenario(config_dir() / "scenarios" / "tight_turn.yaml").trajectory
    law = designed_law()
    for k in range(100):
        law.alteration(MODEL, traj.at(7.0 + 0.001 * k))
    law.alteration(VirtualModel(math.nan, -0.01, 0.55), traj.at(7.1))
    d = traj.at(7.101)
    alpha, omega = law.alteration(MODEL, d)
    assert (alpha, omega) == (alteration_and_rate(MODEL, d)[0], d.omega_radps)
