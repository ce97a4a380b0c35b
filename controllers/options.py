"""A controller's options, checked and typed against its signature before any work.

A controller's options come from ``--option KEY=VALUE`` (text) or from a test definition's
``[controller] options`` table (TOML values).  Each is checked against the keyword parameters of
the controller's constructor, and converted to the type the parameter declares (its annotation,
else the type of its default): ``--option adapt=False`` is the boolean false, not the string
"False" that left adaptation on.  An unknown option names the nearest one.
"""

from __future__ import annotations

import inspect
import json
import math
from typing import Any

from rths.errors import UserError, did_you_mean

__all__ = ["check_options", "option_types"]

#: supplied by the design, never by the user
_SUPPLIED = {"self", "dt", "model"}
_TRUE = {"true", "yes", "on", "1"}
_FALSE = {"false", "no", "off", "0"}


def option_types(name: str) -> dict[str, tuple[str, Any]]:
    """``{option: (declared type, default)}`` of a registered controller."""
    from rths.controllers.base import CONTROLLERS, available

    if name not in CONTROLLERS:
        raise UserError(f"unknown controller {name!r}{did_you_mean(name, available())}; choose one of: "
                        f"{', '.join(sorted(available()))}")
    out = {}
    for p in inspect.signature(CONTROLLERS[name].__init__).parameters.values():
        if p.name in _SUPPLIED or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        annotation = p.annotation if p.annotation is not inspect.Parameter.empty else None
        declared: str | None = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", None)
        if declared is None and p.default is not inspect.Parameter.empty and p.default is not None:
            declared = type(p.default).__name__
        out[p.name] = (declared or "", p.default)
    return out


def _convert(value: Any, declared: str, where: str, text: bool) -> Any:
    kinds = [k.strip() for k in declared.split("|")]
    if not text and isinstance(value, str) and any(k in ("bool", "int", "float") for k in kinds):
        kind = "a boolean (true or false)" if "bool" in kinds else "a number"
        raise UserError(f"{where}: {value!r} is text; write {kind} without quotes")
    if "None" in kinds and (value is None or (isinstance(value, str) and value.lower() in ("none", "null"))):
        return None
    base = next((k for k in kinds if k != "None"), "")
    if base == "bool":
        if isinstance(value, bool):
            return value
        word = str(value).strip().lower()
        if word in _TRUE or word in _FALSE:
            return word in _TRUE
        raise UserError(f"{where}: {value!r} is not a boolean; give true or false")
    if base in ("int", "float"):
        if isinstance(value, str):
            try:
                value = json.loads(value)
            except json.JSONDecodeError:
                raise UserError(f"{where}: {value!r} is not a number") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise UserError(f"{where}: {value!r} is not a finite number")
        if base == "int":
            if value != int(value):
                raise UserError(f"{where}: {value!r} is not a whole number")
            return int(value)
        return float(value)
    if base.startswith(("tuple", "list")):
        if isinstance(value, str):
            try:
                value = json.loads(value)
            except json.JSONDecodeError:
                raise UserError(f"{where}: {value!r} is not a list; give [a, b, ...]") from None
        if not isinstance(value, (list, tuple)):
            raise UserError(f"{where}: {value!r} is not a list; give [a, b, ...]")
        return tuple(value) if base.startswith("tuple") else list(value)
    if base == "str" and not isinstance(value, str):
        raise UserError(f"{where}: {value!r} is not text")
    return value


def check_options(name: str, options: dict, where: str = "--option", *, text: bool = True) -> dict:
    """The options of controller ``name`` converted to their declared types.

    Parameters
    ----------
    name : str
        A registered controller.
    options : dict
        ``{option: value}``; values are text (from the command line) or TOML values.
    where : str
        How the user wrote them (``--option`` or ``controller.options``), for the error.
    text : bool
        Values typed as text (the command line): ``"false"`` is read as the boolean.  Without,
        (a TOML table) a quoted boolean or number is refused: TOML has them unquoted.

    Raises
    ------
    UserError
        An unknown option (with the nearest name) or a value of the wrong type.
    """
    types = option_types(name)
    out = {}
    for key, value in options.items():
        if key not in types:
            listed = ", ".join(types) or "none"
            raise UserError(f"{where} {key}: controller {name!r} has no option {key!r}{did_you_mean(key, types)}; "
                            f"its options are: {listed}")
        out[key] = _convert(value, types[key][0], f"{where} {key}={value}", text)
    return out
