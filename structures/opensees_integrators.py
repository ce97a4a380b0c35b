"""The OpenSees integrators an RTHS can step a model with, by their rths names (:mod:`rths.structures.opensees`).

:data:`OPENSEES_INTEGRATORS` maps each name to the OpenSees ``integrator`` command and the
``algorithm`` and ``test`` it needs for one step of a hybrid test; :func:`opensees_integrator`
builds the ``[structure] integrator`` table of a test definition that names one.
"""

from __future__ import annotations

from dataclasses import dataclass, field


# --------------------------------------------------------------------------------------------
# integrators
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Scheme:
    """An OpenSees transient integrator: positional parameters, how many are required."""

    params: tuple[str, ...] = ()
    required: int = 0
    explicit: bool = False
    defaults: dict[str, float] = field(default_factory=dict)
    meaning: str = ""


#: OpenSees's transient integrators rths sets up by name (each checked to run in openseespy 3.7)
#: with their positional parameters in OpenSees's order.  ``explicit`` ones need the ``Linear``
#: algorithm (OpenSees fails them after one Newton iteration).
OPENSEES_INTEGRATORS: dict[str, _Scheme] = {
    "Newmark": _Scheme(("gamma", "beta"), 2, defaults={"gamma": 0.5, "beta": 0.25},
                       meaning="Newmark (1959); gamma = 1/2, beta = 1/4 is the average acceleration"),
    "HHT": _Scheme(("alpha", "gamma", "beta"), 1,
                   meaning="Hilber-Hughes-Taylor; OpenSees's alpha in [2/3, 1] is 1 + rths's alpha"),
    "GeneralizedAlpha": _Scheme(("alphaM", "alphaF", "gamma", "beta"), 2,
                                meaning="Chung & Hulbert (1993)"),
    "HHTGeneralized": _Scheme(("rhoInf",), 1, meaning="generalized HHT by spectral radius"),
    "TRBDF2": _Scheme(meaning="Bathe's composite trapezoidal / 3-point backward scheme"),
    "Collocation": _Scheme(("theta",), 1, meaning="collocation (theta >= 1)"),
    "WilsonTheta": _Scheme(("theta",), 1, meaning="Wilson's theta method"),
    "Houbolt": _Scheme(meaning="Houbolt's backward-difference scheme"),
    "BackwardEuler": _Scheme(meaning="backward Euler"),
    "CentralDifference": _Scheme(explicit=True, meaning="central difference method"),
    "ExplicitDifference": _Scheme(explicit=True, meaning="explicit difference (lumped mass)"),
    "NewmarkExplicit": _Scheme(("gamma",), 1, explicit=True, defaults={"gamma": 0.5},
                               meaning="Newmark with beta = 0"),
    "HHTExplicit": _Scheme(("alpha", "gamma"), 1, explicit=True, meaning="explicit HHT"),
    "AlphaOS": _Scheme(("alpha", "gamma", "beta"), 1, explicit=True,
                       meaning="alpha operator splitting (Combescure & Pegon 1997)"),
    "AlphaOSGeneralized": _Scheme(("rhoInf",), 1, explicit=True,
                                  meaning="generalized alpha operator splitting"),
    "KRAlphaExplicit": _Scheme(("rhoInf",), 1, explicit=True, meaning="Kolay & Ricles (2014)"),
}
CANONICAL_INTEGRATORS = {name.lower(): name for name in OPENSEES_INTEGRATORS}
#: integrators of static analyses, which a script's gravity analysis may leave behind
STATIC_INTEGRATORS = {"loadcontrol", "displacementcontrol", "arclength", "arclength1",
                       "minunbaldispnorm", "hsconstraint", "eqpath"}

DEFAULT_INTEGRATOR = ("Newmark", (0.5, 0.25), False)
DEFAULT_TEST = ("NormDispIncr", 1e-8, 25)


def resolve_integrator(spec: dict) -> tuple[str, tuple, bool]:
    """``{"name": ..., params...}`` or ``{"name": ..., "args": [...]}`` -> (name, args, explicit)."""
    spec = dict(spec)
    name = str(spec.pop("name", "")).strip()
    args = spec.pop("args", None)
    explicit = spec.pop("explicit", None)
    known = ", ".join(OPENSEES_INTEGRATORS)
    canonical = CANONICAL_INTEGRATORS.get(name.lower())
    if canonical is None:
        if args is None:
            raise ValueError(f"integrator {name!r} is not one rths knows ({known}); for another "
                             f"OpenSees integrator give its positional arguments, e.g. "
                             f"{{name = \"{name or 'X'}\", args = [...], explicit = false}}")
        if spec:
            raise ValueError(f"integrator {name!r}: give its parameters in args, not as "
                             f"{', '.join(sorted(spec))}")
        return name, tuple(float(a) for a in args), bool(explicit)
    scheme = OPENSEES_INTEGRATORS[canonical]
    if explicit is not None and bool(explicit) != scheme.explicit:
        raise ValueError(f"integrator {canonical} is {'explicit' if scheme.explicit else 'implicit'}; "
                         f"drop explicit = {str(bool(explicit)).lower()}")
    if args is not None:
        if spec:
            raise ValueError(f"integrator {canonical}: give either args or named parameters")
        return canonical, tuple(float(a) for a in args), scheme.explicit
    unknown = sorted(set(spec) - set(scheme.params))
    if unknown:
        valid = ", ".join(scheme.params) or "none"
        raise ValueError(f"integrator {canonical} has no parameter {', '.join(unknown)}; "
                         f"its parameters are: {valid}")
    values = {**scheme.defaults, **spec}
    out = []
    for i, p in enumerate(scheme.params):
        if p not in values:
            if i < scheme.required:
                raise ValueError(f"integrator {canonical} needs {p} ({scheme.meaning})")
            break  # optional trailing parameters: OpenSees's own defaults
        out.append(float(values[p]))
    missing = [p for p in scheme.params[len(out):] if p in values]
    if missing:
        raise ValueError(f"integrator {canonical}: {', '.join(missing)} needs "
                         f"{', '.join(scheme.params[:scheme.params.index(missing[0])])} too "
                         f"(OpenSees takes them in this order)")
    return canonical, tuple(out), scheme.explicit


def opensees_integrator(name: str, **params: float) -> dict:
    """The OpenSees integrator equal to an rths integrator on a linear model.

    ``newmark`` (``beta``, ``gamma``) and ``caam`` are OpenSees's ``Newmark``; ``hht-alpha``
    (rths's ``alpha`` in [-1/3, 0]) is ``HHT`` with OpenSees's ``alpha = 1 + alpha``; ``cdm`` is
    ``CentralDifference`` (same displacements and velocities from a record that starts at zero;
    OpenSees's acceleration is the backward difference of its velocities, rths's the equilibrium
    one).  ``tests/structures/test_opensees.py`` checks each against the built-in scheme.
    OpenSees's NewmarkExplicit is not rths's ``newmark-explicit`` in a hybrid test (module notes).

    Returns
    -------
    dict
        The test definition's ``integrator`` table, e.g. ``{"name": "HHT", "alpha": 0.95}``.

    Raises
    ------
    ValueError
        For an rths integrator that has no OpenSees twin (the message lists those that do).
    """
    from rths.structures.integrators import INTEGRATORS

    key = str(name).strip().lower()
    cls = INTEGRATORS.get(key)
    twins = "cdm, newmark, caam, hht-alpha"
    if cls is None or key not in twins.split(", "):
        raise ValueError(f"rths integrator {name!r} has no OpenSees equivalent here; use one of "
                         f"{twins}, or name an OpenSees integrator in the test definition")
    unknown = sorted(set(params) - set(cls.params))
    if unknown:
        raise ValueError(f"integrator {key!r} has no parameter {', '.join(unknown)}; valid: "
                         f"{', '.join(cls.params) or 'none'}")
    p = {**cls.params, **{k: float(v) for k, v in params.items()}}
    if key == "newmark":
        return {"name": "Newmark", "gamma": p["gamma"], "beta": p["beta"]}
    if key == "caam":
        return {"name": "Newmark", "gamma": 0.5, "beta": 0.25}
    if key == "hht-alpha":
        return {"name": "HHT", "alpha": 1.0 + p["alpha"]}
    return {"name": "CentralDifference"}
