"""Scenario counts (5.15), (5.18), (5.21) and the validation count of Sec. 5.5.4."""

import math

import pytest
from scipy.special import comb

from agents.scenario_count import n_explicit, n_finite_horizon, n_receding, n_validation


def tail(n: int, d: int, eps: float) -> float:
    """sum_{i=0}^{d} C(n, i) eps^i (1 - eps)^(n - i), written out as printed in (5.15)."""
    return sum(comb(n, i, exact=True) * eps**i * (1 - eps) ** (n - i) for i in range(d + 1))


def test_thesis_numbers():
    assert n_finite_horizon(0.1, 1e-6, 48) == 876  # Sim 1, d = 4M = 48
    assert n_receding(0.1, 4) == 39  # (5.21), zeta = 4 (2-norm program)
    assert n_receding(0.1, 6) == 59  # (5.21), zeta = 6 (component-wise program)
    assert n_validation(0.05, 1e-6) == 270  # Sec. 5.5.4


def test_5_15_is_the_smallest_n_satisfying_the_printed_sum():
    for eps, beta, d in ((0.1, 1e-6, 48), (0.05, 1e-3, 10), (0.2, 1e-9, 4)):
        n = n_finite_horizon(eps, beta, d)
        assert tail(n, d, eps) <= beta < tail(n - 1, d, eps)
        assert n <= n_explicit(eps, beta, d)  # the explicit bound is sufficient, not tight


def test_tight_rule_sums_to_d_minus_one():
    n = n_finite_horizon(0.1, 1e-6, 48, tight=True)
    assert n == 863
    assert tail(n, 47, 0.1) <= 1e-6 < tail(n - 1, 47, 0.1)


def test_5_18_closed_form_and_the_sim1_violation_bound():
    assert n_receding(0.1, 48) == 479  # N >= d/eps - 1
    assert n_receding(0.25, 3) == 11
    # Sec. 5.5.1: N = 876 in (5.17) gives an asymptotic violation ratio bound 48/877 ~ 0.055;
    # with zeta = 4 (the first-step constraint) 4/877 = 0.0046, the value the thesis quotes.
    assert 4 / (876 + 1) == pytest.approx(0.0046, abs=5e-5)


def test_validation_count_is_the_smallest():
    n = n_validation(0.05, 1e-6)
    assert (1 - 0.05) ** n <= 1e-6 < (1 - 0.05) ** (n - 1)
    assert n == math.ceil(math.log(1e-6) / math.log(0.95))


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.1, 1.5])
def test_bad_epsilon_is_rejected(bad):
    with pytest.raises(ValueError, match="epsilon"):
        n_finite_horizon(bad, 1e-6, 48)
    with pytest.raises(ValueError, match="epsilon"):
        n_receding(bad, 4)
