"""Tests with several experimental sites: the labs of a definition, their names and their views.

A test may couple several specimens in several labs to one numerical model, as the distributed
tests the field is known for do: MOST (Spencer et al. 2004, UI-SimCor: two experimental sites and
a numerical one), the distributed substructure tests of Watanabe et al. (2001), OpenFresco's
two-column frame with each column at its own site.  Each lab is a named table::

    [experimental.A]          # floor 1 of the benchmark frame, its actuator behind its own CAN bus
    interface = [1]
    setup = "can"
    bus = "udp:"

    [experimental.B]          # floor 2, a second specimen in another lab, emulated in its process
    interface = [2]
    setup = "emulated"

    [experimental.B.controller]    # optional: the lab's own controller (default: [controller])
    name = "pi-lead"

    [sites.experimental.B]    # optional: where lab B listens
    listen = ["tcp/127.0.0.1:7449"]

The labs' interfaces, in the order of their tables, are the numerical model's actuator DOFs.
A test with one experimental site keeps the ``[experimental]`` table and its meaning.

Every lab runs the code of a one-site test: :func:`lab_view` gives the definition a lab sees
(its own section as ``[experimental]``, its controller and identification, its endpoints), so
the experimental site, its setup, its controller design and its limits are those of today.

References
----------
.. [1] B. F. Spencer, A. Elnashai, D. Kuchma et al., "Multi-site soil-structure-foundation
   interaction test (MISST)", NEES report, University of Illinois, 2006; and O.-S. Kwon,
   A. S. Elnashai and B. F. Spencer, "A framework for distributed analytical and hybrid
   simulations", Struct. Eng. Mech. 30(3), 331-350, 2008 (UI-SimCor, the MOST test of 2004).
.. [2] Y. Watanabe, M. Nakashima et al., "Distributed substructure pseudo-dynamic testing on the
   Internet" (in Japanese), and M. Nakashima, "Development, potential and limitations of
   real-time online (pseudo-dynamic) testing", Phil. Trans. R. Soc. A 359, 1851-1867, 2001.
.. [3] A. Schellenberg, H. Huang and S. Mahin, "Structure-independent hybrid simulation of a
   two-column frame, geographically distributed" (OpenFresco examples), 2008.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rths.errors import UserError

if TYPE_CHECKING:  # pragma: no cover
    from rths.config.definition import TestDefinition

__all__ = ["SITE", "lab_names", "site_id", "site_ids", "lab_of", "lab_view", "lab_views", "interface_columns",
           "check_labs", "floors", "vrths_partition"]

#: the site id of a test's one experimental site (and the prefix of each named lab's)
SITE = "experimental"


def lab_names(defn: TestDefinition) -> list[str | None]:
    """The labs' names in interface order; ``[None]`` for a test with one experimental site."""
    return list(defn.labs) or [None]


def site_id(name: str | None) -> str:
    """The site id of lab ``name`` (``experimental.A``); ``experimental`` for the one site."""
    return SITE if name is None else f"{SITE}.{name}"


def site_ids(defn: TestDefinition) -> list[str]:
    """Every experimental site's id, in interface order."""
    return [site_id(n) for n in lab_names(defn)]


def lab_of(defn: TestDefinition, site: str) -> str | None:
    """The lab name of a site id (``experimental.A`` -> ``A``); a ``UserError`` lists the labs."""
    for name in lab_names(defn):
        if site_id(name) == site:
            return name
    raise UserError(f"no experimental site {site!r} in test {defn.test.name}; its sites are: "
                    + ", ".join(site_ids(defn)))


def interface_columns(defn: TestDefinition) -> dict[str | None, list[int]]:
    """Which actuator columns of the numerical model each lab drives (``{name: [i, ...]}``)."""
    out, i = {}, 0
    for name in lab_names(defn):
        n = len(defn.labs[name].interface) if name is not None else 1
        out[name] = list(range(i, i + n))
        i += n
    return out


def floors(defn: TestDefinition) -> list[int]:
    """The 0-based floors of a ``vrths`` structure the labs drive, in interface order."""
    if not defn.labs:
        return [0]
    return [f - 1 for name in defn.labs for f in defn.labs[name].interface if isinstance(f, int)]


def vrths_partition(defn: TestDefinition):
    """The benchmark case of a ``vrths`` test with its labs' specimens
    (:func:`rths.structures.benchmark.vrths_case`): floor 1's is the benchmark's own, part of
    the frame; a specimen at floor 2 or 3 is added to the frame (the frame less two benchmark
    specimens would leave an indefinite numerical stiffness).  The actuators are in the labs'
    order."""
    from rths.structures.benchmark import vrths_case

    fl = floors(defn)
    return vrths_case(defn.structure.case, floors=tuple(fl), added=tuple(f for f in fl if f != 0))


def lab_view(defn: TestDefinition, name: str | None) -> TestDefinition:
    """The definition lab ``name`` runs: its section as ``[experimental]``, its own controller and
    identification (or the test's), its endpoints as ``[sites.experimental]``.

    Validated as a one-site definition (its limits, rates and specimen), so a lab's code is that
    of a one-site test.  ``name`` None returns ``defn`` (a one-site test).
    """
    from rths.config.definition import TestDefinition

    if name is None:
        if defn.labs:
            raise UserError(f"test {defn.test.name} has several experimental sites ({', '.join(defn.labs)}); "
                            "name one (--name NAME)")
        return defn
    if name not in defn.labs:
        raise UserError(f"no experimental site {name!r} in test {defn.test.name}; its labs are: {', '.join(defn.labs)} "
                        "(the [experimental.<name>] tables)")
    lab = defn.labs[name]
    data = defn.model_dump(by_alias=True)
    data.pop("labs")
    data["experimental"] = lab.model_dump(by_alias=True, exclude={"interface", "controller", "identification"})
    if lab.controller is not None:
        data["controller"] = lab.controller.model_dump(by_alias=True)
    if lab.identification is not None:
        data["identification"] = lab.identification.model_dump(by_alias=True)
    sites = data["sites"]
    endpoints = sites.pop("labs")
    sites["experimental"] = endpoints.get(name) or {"listen": ["tcp/127.0.0.1:0"], "connect": []}
    view = TestDefinition.model_validate(data)
    view.base_dir = defn.base_dir
    return view


def lab_views(defn: TestDefinition) -> dict[str, TestDefinition]:
    """``{site id: the definition that lab runs}`` for every experimental site."""
    return {site_id(n): lab_view(defn, n) for n in lab_names(defn)}


def check_labs(defn: TestDefinition) -> None:
    """The multi-site fields are consistent (``ValueError`` naming the field and the fix)."""
    from pydantic import ValidationError

    from rths.config.definition import _LAB_NAME

    kind = defn.structure.kind
    if kind == "mr-damper-building":
        raise ValueError("experimental: the MR damper test has one lab (the damper in the building's first storey); "
                         "use one [experimental] table")
    if defn.structure.interface is not None:
        raise ValueError("structure.interface: with several experimental sites each names its own DOFs "
                         "(experimental.<name>.interface); remove structure.interface")
    seen: dict = {}
    for name, lab in defn.labs.items():
        if not _LAB_NAME.match(name):
            raise ValueError(f"experimental.{name}: a lab's name is 1-32 letters, digits, '-' or '_', starting with a "
                             "letter or digit (it names the site's keys, files and certificate)")
        where = f"experimental.{name}.interface"
        if len(lab.interface) != 1:
            raise ValueError(f"{where}: one actuator per lab (got {len(lab.interface)} DOFs); give each actuator its "
                             "own lab, or run the several-actuator frame as the multi-actuator experiment")
        for dof in lab.interface:
            which: tuple[int, ...]
            if kind == "vrths":
                if isinstance(dof, list) or not 1 <= dof <= 3:
                    raise ValueError(f"{where}: give the benchmark frame's floors, 1..3 (got {dof!r})")
                label, which = f"floor {dof}", (dof,)
            else:
                if not (isinstance(dof, list) and len(dof) == 2):
                    raise ValueError(f"{where}: an OpenSees model's interface is [node, dof] pairs (got {dof!r})")
                label, which = f"node {dof[0]} dof {dof[1]}", tuple(dof)
            if which in seen:
                raise ValueError(f"{where}: {label} is lab {seen[which]}'s already; each lab drives its own DOFs")
            seen[which] = name
    for name in defn.sites.labs:
        if name not in defn.labs:
            raise ValueError(f"sites.experimental.{name}: no lab {name!r}; the labs are {', '.join(defn.labs)}")
    for name in defn.labs:   # each lab is a valid one-site test of its own
        try:
            lab_view(defn, name)
        except ValidationError as exc:
            err = exc.errors()[0]
            field = ".".join(str(p) for p in err["loc"]).replace("experimental.", "", 1)
            msg = err["msg"].removeprefix("Value error, ").replace("experimental.", f"experimental.{name}.")
            raise ValueError(f"experimental.{name}" + (f".{field}" if field and field != "experimental" else "")
                             + f": {msg}") from None
    _check_rates(defn)


def _check_rates(defn: TestDefinition) -> None:
    """One numerical step for every lab: the step the test's rate plan chooses
    (:func:`rths.config.rates.rate_plan`) is the one each lab's own plan chooses, a whole number of
    each lab's actuator periods."""
    from rths.config.rates import rate_plan

    numerical_hz = rate_plan(defn).numerical_hz
    for name in defn.labs:
        plan = lab_view(defn, name).rates
        if abs(plan.numerical_hz - numerical_hz) > 1e-9 * numerical_hz:
            raise ValueError(f"experimental.{name}.actuator_rate_hz = {plan.actuator_hz:g}: the labs share one numerical "
                             f"step ({numerical_hz:g} Hz for this test, {plan.numerical_hz:g} Hz for lab {name}'s clock); "
                             "give test.rate_hz, of which every lab's actuator_rate_hz is a whole multiple")
