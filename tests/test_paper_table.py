"""config/paper.yaml reproduces the README's paper table (its RMS figures, to 1e-6 m):
`proposed` on every row, and every column on the shortest row (tight_turn)."""

import re

import pytest

from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from sim.lockstep.run import run
from sim.scenario.files import load_scenario

README = config_dir().parent / "README.md"
PAPER = load_config(config_dir() / "paper.yaml")


def paper_table() -> dict[tuple[str, str], float]:
    """(scenario, controller) → RMS [m] from the README's table under '## Results'."""
    text = README.read_text(encoding="utf-8").split("## Results", 1)[1]
    lines = [ln for ln in text.splitlines() if ln.startswith("|")]
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    controllers = [re.sub(r" RMS.*", "", c) for c in head[2:]]
    table = {}
    for ln in lines[2:]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if len(cells) != len(head):
            break
        for name, cell in zip(controllers, cells[2:], strict=True):
            table[cells[0], name] = float(cell.split()[0]) * 1e-3  # mm
    return table


TABLE = paper_table()
CASES = sorted({k for k in TABLE if k[1] == "proposed" or k[0] == "tight_turn"})


def test_the_table_has_the_paper_rows_and_the_new_law():
    assert {s for s, _ in TABLE} >= {"s_curve", "tight_turn", "lane_change", "figure_eight",
                                      "fast_s_curve"}
    assert {c for _, c in TABLE} >= {"proposed", "proposed-ff", "conventional"}


def test_paper_config_has_the_papers_gains():
    g = PAPER.controller.gains.resolve()
    assert (g.kx, g.ky, g.ktheta) == (1.0, 1.0, 0.81)
    assert PAPER.loop.period_s == 0.001 and PAPER.controller.filter_cutoff_hz == 10


@pytest.mark.parametrize(("scenario", "controller"), CASES, ids=["/".join(c) for c in CASES])
def test_paper_config_reproduces_the_readme_table(scenario, controller):
    s = load_scenario(config_dir() / "scenarios" / f"{scenario}.yaml")
    result = run(s, controller, PAPER)
    assert result.rms_position_error_m == pytest.approx(TABLE[scenario, controller], abs=1e-6)
