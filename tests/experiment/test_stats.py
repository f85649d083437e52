"""Statistics of paired runs, against known answers."""

import pytest

from platoonlc.experiment.stats import mcnemar_exact


@pytest.mark.parametrize(("gained", "lost", "p"), [
    (0, 0, 1.0), (2, 3, 1.0), (0, 1, 1.0),
    (0, 5, 2 / 32),  # the most uneven split of 5: 2 * (1/2)^5
    (1, 9, 2 * (1 + 10) / 1024),  # 2 * P(X <= 1), X ~ Bin(10, 1/2)
    (12, 2, 2 * (1 + 14 + 91) / 2 ** 14)])
def test_mcnemar_exact_known_answers(gained, lost, p):
    assert mcnemar_exact(gained, lost) == pytest.approx(p, rel=1e-12)
    assert mcnemar_exact(lost, gained) == mcnemar_exact(gained, lost)


def test_mcnemar_exact_many_pairs():
    assert mcnemar_exact(1000, 1000) == 1.0
    assert mcnemar_exact(0, 2000) == 0.0  # 2^-1999 is below the smallest float
    assert 0.0 < mcnemar_exact(560, 440) < 2e-4
