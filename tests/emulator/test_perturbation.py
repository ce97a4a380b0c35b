"""Perturbed benchmark plants: statistics, untouched fields, reproducibility."""

from dataclasses import fields

import numpy as np
import pytest

from rths.emulator import BENCHMARK_PARAMS, PERTURBATION_SIGMA, perturbed, perturbed_set

SIGMA = {"a3": 1.3, "b1": 3.3, "b2": 3.3e3, "ke": 5e4}  # Silva et al. 2020


def test_sigmas_are_the_benchmark_values():
    assert PERTURBATION_SIGMA == SIGMA


def test_statistics_over_many_draws():
    n = 4000
    runs = perturbed_set(BENCHMARK_PARAMS, n, seed=7)
    for name, sigma in SIGMA.items():
        values = np.array([getattr(p, name) for p in runs])
        mu = getattr(BENCHMARK_PARAMS, name)
        assert abs(values.mean() - mu) < 4 * sigma / np.sqrt(n)
        assert values.std(ddof=1) == pytest.approx(sigma, rel=4 / np.sqrt(2 * n))
    draws = np.array([[getattr(p, k) for k in SIGMA] for p in runs])
    corr = np.corrcoef(draws.T)
    assert np.all(np.abs(corr - np.eye(4)) < 4 / np.sqrt(n))


def test_untouched_fields_unchanged():
    for p in perturbed_set(BENCHMARK_PARAMS, 20, seed=1):
        for f in fields(p):
            if f.name not in SIGMA:
                assert getattr(p, f.name) == getattr(BENCHMARK_PARAMS, f.name)
            else:
                assert getattr(p, f.name) != getattr(BENCHMARK_PARAMS, f.name)


def test_seed_reproducibility():
    assert perturbed_set(BENCHMARK_PARAMS, 20, seed=3) == perturbed_set(BENCHMARK_PARAMS, 20, seed=3)
    assert perturbed_set(BENCHMARK_PARAMS, 20, seed=3) != perturbed_set(BENCHMARK_PARAMS, 20, seed=4)
    assert perturbed_set(BENCHMARK_PARAMS, 5, seed=3) == perturbed_set(BENCHMARK_PARAMS, 20, seed=3)[:5]
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    assert perturbed(BENCHMARK_PARAMS, rng_a) == perturbed(BENCHMARK_PARAMS, rng_b)


def test_bad_input():
    with pytest.raises(ValueError, match="rng"):
        perturbed(BENCHMARK_PARAMS, 3)
    with pytest.raises(ValueError, match="n must"):
        perturbed_set(BENCHMARK_PARAMS, -1)
    with pytest.raises(ValueError, match="unknown parameter"):
        perturbed(BENCHMARK_PARAMS, np.random.default_rng(0), {"zz": 1.0})
