"""The statistics `make bench` reports beside its counts (tests/bench.py)."""

import numpy as np

from tests.bench import rate_ratio_interval


def test_the_stall_ratio_interval_covers_the_true_ratio_as_often_as_it_says():
    """Poisson counts at the reload bench's sizes (27,000 and 9,000 cycles) and a true ratio
    of 1.5: the 95 % interval holds it in 95 % of draws or more (Clopper–Pearson is
    conservative), and is no wider than needed: it excludes 1.0 once counts are large."""
    rng = np.random.default_rng(7)
    n1, n2, rate = 27_000, 9_000, 4e-4
    draws = [(rng.poisson(1.5 * rate * n1), rng.poisson(rate * n2)) for _ in range(2000)]
    held = [lo <= 1.5 <= hi for lo, hi in (rate_ratio_interval(k1, k2, n1, n2)
                                           for k1, k2 in draws)]
    assert 0.95 <= np.mean(held) <= 0.995
    lo, hi = rate_ratio_interval(1500, 333, 2_700_000, 900_000)  # 100 × the counts
    assert 1.0 < lo < 1.5 < hi < 2.0
    assert rate_ratio_interval(0, 0, n1, n2) == [0.0, float("inf")]
    assert rate_ratio_interval(1, 0, n1, n2)[1] == float("inf")  # no quiet stall: unbounded
