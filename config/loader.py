"""One loader and one error formatter for every file a user writes (test definitions, campaigns).

:func:`read_toml_file` reads a TOML file into its table, and names the file and the problem in one
:class:`~rths.errors.UserError` when it is missing, not text or not TOML; :func:`validation_message`
turns pydantic's validation errors into the one line that names each wrong field and its fix.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from pydantic import ValidationError

from rths.errors import UserError

__all__ = ["read_toml_file", "validation_message"]

#: pydantic's tags of the validators and union branches it tried, which a user never wrote:
#: ``function-after[...]``, ``dict[any,any]``, and bare type names (whole words: ``str`` must not
#: drop ``structure``)
_BRANCH_LOCS = {"str", "int", "float", "bool", "dict", "list", "tuple", "none"}


def _written(part) -> bool:
    """Whether a part of an error's location is a field the user wrote."""
    text = str(part)
    return "[" not in text and text not in _BRANCH_LOCS


def read_toml_file(path: str | Path, what: str) -> dict:
    """The table of the TOML file ``path``, a ``what`` (``"test definition"``, ``"campaign"``)."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{p}: no such {what} file")
    try:
        return tomllib.loads(p.read_text())
    except UnicodeDecodeError:
        raise UserError(f"{p}: not a text file; a {what} is TOML") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{p}: not valid TOML: {exc}") from None


def validation_message(exc: ValidationError, source: str, example: str, rename: dict[str, str] | None = None) -> str:
    """``source: field: what is wrong; ...`` for the first three errors of ``exc``; an unknown
    field points to the ``example`` file.  ``rename`` maps a location's prefix to what the user
    wrote (an internal field name to the user's table); a check across fields that names its
    field itself (``experimental.A.interface: ...``) is not prefixed with ``file``."""
    lines = []
    for err in exc.errors()[:3]:
        where = ".".join(str(p) for p in err["loc"] if _written(p)) or "file"
        for old, new in (rename or {}).items():
            if where.startswith(old):
                where = new + where[len(old):]
                break
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = f"unknown field; remove it or check its spelling (see {example})"
        elif err["type"] == "literal_error":
            msg = f"{msg} (got {err.get('input')!r})"
        lines.append(msg if where == "file" and "." in msg.split(":", 1)[0] else f"{where}: {msg}")
    more = len(exc.errors()) - 3
    return f"{source}: " + "; ".join(lines) + (f" (and {more} more)" if more > 0 else "")
