"""The test definition's ``[structure]`` table of an OpenSees model, and the substructure it builds.

:class:`OpenSeesSpec` validates the table (the script, the interface and recorded DOFs, the ground
motion's DOF, the integrator) field by field; :func:`opensees_substructure` builds the
:class:`~rths.structures.opensees.OpenSeesSubstructure` the numerical site runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from rths.errors import UserError
from rths.structures.opensees import OpenSeesSubstructure
from rths.structures.opensees_integrators import (
    CANONICAL_INTEGRATORS,
    OPENSEES_INTEGRATORS,
    opensees_integrator,
    resolve_integrator,
)

__all__ = ["OpenSeesSpec", "opensees_substructure"]


# --------------------------------------------------------------------------------------------
# the test definition's [structure] table
# --------------------------------------------------------------------------------------------
DofPair = tuple[int, int]


class OpenSeesSpec(BaseModel):
    """``[structure]`` of a test definition for an OpenSees model.

    ``opensees`` is the script (relative to the test definition's folder), ``interface`` the
    ``[node, dof]`` of each actuator, ``integrator`` the transient integrator (a table, see
    :data:`OPENSEES_INTEGRATORS`, or a name: an OpenSees integrator without parameters to give,
    or an rths integrator that has an OpenSees twin, :func:`opensees_integrator`), ``record``
    further DOFs whose displacements are recorded, and ``ground_motion_dof`` the direction of the
    base excitation.  ``kind = "opensees"`` and ``case`` (the vRTHS benchmark case whose
    reference response the criteria use) belong to the test definition; the model does not read
    them.
    """

    model_config = ConfigDict(extra="forbid")

    kind: Literal["opensees"] = "opensees"
    case: int | None = Field(None, ge=1, le=4)
    opensees: str = Field(min_length=1)
    interface: list[DofPair] = Field(min_length=1)
    integrator: str | dict[str, Any] | None = None
    record: list[DofPair] = Field(default_factory=list)
    ground_motion_dof: int = Field(1, ge=1, le=6)

    @field_validator("interface", "record")
    @classmethod
    def _dofs_from_one(cls, pairs: list[DofPair]) -> list[DofPair]:
        for node, dof in pairs:
            if dof < 1:
                raise ValueError(f"dof {dof} of node {node}: OpenSees numbers DOFs from 1")
        return pairs

    @field_validator("integrator")
    @classmethod
    def _integrator_table(cls, value: str | dict | None) -> dict | None:
        if isinstance(value, str):
            if value.strip().lower() in CANONICAL_INTEGRATORS:
                return {"name": CANONICAL_INTEGRATORS[value.strip().lower()]}
            try:
                return opensees_integrator(value)
            except ValueError as exc:
                raise ValueError(f"{exc}; OpenSees integrators: {', '.join(OPENSEES_INTEGRATORS)}") from None
        return value

    @model_validator(mode="after")
    def _integrator_known(self) -> OpenSeesSpec:
        if self.integrator is not None:
            if "name" not in self.integrator:
                raise ValueError('integrator needs a name, e.g. {name = "Newmark", gamma = 0.5, '
                                 'beta = 0.25}')
            resolve_integrator(self.integrator)
        return self


#: how to fix each field of the spec, quoted in its errors
_FIXES = {
    "opensees": 'name the openseespy model script, e.g. opensees = "model.py"',
    "interface": "give one [node, dof] per actuator, e.g. interface = [[1, 1]]",
    "record": "give [node, dof] pairs, e.g. record = [[2, 1], [3, 1]]",
    "integrator": 'e.g. integrator = {name = "Newmark", gamma = 0.5, beta = 0.25}',
    "ground_motion_dof": "the direction of the base excitation, 1 (x) by default",
    "kind": 'an OpenSees model is kind = "opensees"',
    "case": "the vRTHS benchmark case 1..4 whose reference the criteria use",
}


def _spec_error(exc: ValidationError, table: str) -> UserError:
    lines = []
    for err in exc.errors():
        loc = err["loc"]
        where = ".".join(str(p) for p in loc)
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = f"unknown field; the fields are {', '.join(OpenSeesSpec.model_fields)}"
        if not loc:  # the model-level check is the integrator's
            where = "integrator"
        fix = None if err["type"] == "extra_forbidden" else _FIXES.get(str(loc[0]) if loc else "integrator")
        lines.append(f"[{table}] {where}: {msg}" + (f" ({fix})" if fix else ""))
    return UserError("; ".join(lines))


def opensees_substructure(spec: dict, base_dir: str | Path, ground_motion, dt: float, *,
                          interface_mass=0.0, n_steps: int | None = None,
                          table: str = "structure") -> OpenSeesSubstructure:
    """Build an :class:`OpenSeesSubstructure` from a test definition's ``[structure]`` table.

    Parameters
    ----------
    spec : dict
        ``{"opensees": "model.py", "interface": [[node, dof], ...], "integrator": {...},
        "record": [[node, dof], ...], "ground_motion_dof": 1}`` (see :class:`OpenSeesSpec`); the
        test definition's ``kind``, ``case`` and ``k_exp`` may be in it.
    base_dir : str or Path
        Folder the script path is relative to (the test definition's).
    ground_motion : GroundMotion or array_like or None
        The scaled record (resampled to ``1/dt`` here) or samples at ``dt``.
    dt : float
        Step of the test (s).
    interface_mass : float or array_like
        The experimental substructure's mass at the interface DOFs (``[experimental]``'s
        specimen ``me``), whose inertial load the numerical side carries.
    n_steps : int, optional
        Steps of the test (default: the record's length).
    table : str
        Name of the table, for error messages.

    Raises
    ------
    rths.errors.UserError
        Naming the field and its fix for a wrong spec, a missing script or a script that fails.
    """
    # k_exp (the loop's operator splitting) is a field of [structure] but not of the model
    spec = {key: value for key, value in spec.items() if key != "k_exp"}
    try:
        parsed = OpenSeesSpec.model_validate(spec)
    except ValidationError as exc:
        raise _spec_error(exc, table) from None
    script = Path(base_dir) / parsed.opensees
    if not script.is_file():
        raise UserError(f"[{table}] opensees: no such file {script} ({_FIXES['opensees']}, relative "
                        f"to {Path(base_dir)})")
    return OpenSeesSubstructure(script, parsed.interface, dt, ground_motion=ground_motion,
                                n_steps=n_steps, integrator=parsed.integrator, record=parsed.record,
                                ground_motion_dof=parsed.ground_motion_dof,
                                interface_mass=interface_mass)
