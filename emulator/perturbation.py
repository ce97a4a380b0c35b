"""Parameter perturbation of the transfer system for robustness studies.

The virtual RTHS benchmark (Silva et al., MSSP 2020; its section 2) evaluates a
controller on perturbed plants: each perturbed run draws ``mu + sigma * randn`` for ``a3``
(sigma 1.3), ``b1`` (3.3), ``b2`` (3.3e3) and ``ke`` (5e4), ``mu`` the nominal value, and asks for
at least 20 runs per case.  Every other field is kept at its nominal value (in particular the
specimen damping ``ce`` is not recomputed from the perturbed ``ke``).  Draws are not truncated,
as in the benchmark (``a3`` is negative with probability about 0.6 %).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .transfer_system import ServoHydraulicParams

__all__ = ["PERTURBATION_SIGMA", "perturbed", "perturbed_set"]

#: Standard deviations of the perturbed parameters (its section 2), in draw order.
PERTURBATION_SIGMA: dict[str, float] = {"a3": 1.3, "b1": 3.3, "b2": 3.3e3, "ke": 5e4}


def perturbed(params: ServoHydraulicParams, rng: np.random.Generator,
              sigma: dict[str, float] | None = None) -> ServoHydraulicParams:
    """One perturbed copy of ``params``: ``mu + sigma * randn`` for each field of ``sigma``.

    Parameters
    ----------
    params : ServoHydraulicParams
        Nominal values (the means).
    rng : numpy.random.Generator
        Source of the normal draws (one per field, in the order of ``sigma``).
    sigma : dict, optional
        Field -> standard deviation; default :data:`PERTURBATION_SIGMA`.
    """
    if not isinstance(params, ServoHydraulicParams):
        raise ValueError(f"params must be a ServoHydraulicParams, got {type(params).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a numpy.random.Generator, e.g. numpy.random.default_rng(seed)")
    sigma = PERTURBATION_SIGMA if sigma is None else sigma
    for name in sigma:
        if not hasattr(params, name):
            raise ValueError(f"sigma names an unknown parameter {name!r}; use fields of ServoHydraulicParams")
    z = rng.standard_normal(len(sigma))
    return replace(params, **{name: getattr(params, name) + s * zi
                              for (name, s), zi in zip(sigma.items(), z)})


def perturbed_set(params: ServoHydraulicParams, n: int, seed=None,
                  sigma: dict[str, float] | None = None) -> list[ServoHydraulicParams]:
    """``n`` perturbed copies of ``params`` drawn from ``numpy.random.default_rng(seed)``.

    The same seed gives the same list, and the first ``k`` entries of a longer set equal a set
    of ``k``.
    """
    if not (isinstance(n, (int, np.integer)) and n >= 0):
        raise ValueError(f"n must be a non-negative number of runs, got {n!r}")
    rng = np.random.default_rng(seed)
    return [perturbed(params, rng, sigma) for _ in range(int(n))]
