"""JSON Schemas of rths's input files, for editors that complete and check TOML.

The schemas are generated from the pydantic models that validate the files (the test definition,
the campaign file, the emulator host's configuration: ``rths schema`` names them), so they cannot
drift from what rths accepts.  Editors' TOML language server, Taplo (and Even Better TOML, the VS Code extension built
on it), implements JSON Schema Draft 4, while pydantic writes Draft 2020-12: :func:`draft4`
rewrites the few constructs that differ (``prefixItems``, numeric ``exclusiveMinimum``, ``const``)
and drops the ``null`` branch of optional fields (TOML has no null: an unset field is absent).

A TOML file names its schema on its first line, which Taplo reads::

    #:schema ./rths-test.schema.json

References
----------
JSON Schema Draft 4 (draft-zyp-json-schema-04, draft-fge-json-schema-validation-00); Taplo,
"Developing Schemas" (Draft 4 features, the ``x-taplo`` extension).
"""

from __future__ import annotations

import copy
from typing import Any

__all__ = ["model_schema", "draft4"]

_DRAFT4 = "http://json-schema.org/draft-04/schema#"


def draft4(schema: Any) -> Any:
    """A Draft 2020-12 schema (pydantic's) rewritten for Draft 4 validators (Taplo's); a new object."""
    node = copy.deepcopy(schema)
    return _rewrite(node)


def _rewrite(node: Any) -> Any:
    if isinstance(node, list):
        return [_rewrite(v) for v in node]
    if not isinstance(node, dict):
        return node
    node = {k: _rewrite(v) for k, v in node.items()}
    if "prefixItems" in node:                      # a tuple: Draft 4's array form of "items"
        node["items"] = node.pop("prefixItems")
    for bound, plain in (("exclusiveMinimum", "minimum"), ("exclusiveMaximum", "maximum")):
        value = node.get(bound)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            node[plain], node[bound] = value, True
    if "const" in node:
        node["enum"] = [node.pop("const")]
    for key in ("anyOf", "oneOf"):
        if key in node:
            branches = [b for b in node[key] if b != {"type": "null"}]
            if len(branches) == 1 and "$ref" not in branches[0]:
                del node[key]
                node.update({k: v for k, v in branches[0].items() if k not in node})
            else:
                node[key] = branches
    if node.get("default", 0) is None:              # an optional field's "unset"
        del node["default"]
    return node


def model_schema(model, title: str, description: str) -> dict:
    """The Draft 4 JSON Schema of a pydantic ``model`` (rths's own bookkeeping fields left out)."""
    schema = draft4(model.model_json_schema(by_alias=True))
    for field, info in model.model_fields.items():   # never written in a file
        if info.exclude:
            schema["properties"].pop(info.alias or field, None)
    return {"$schema": _DRAFT4, "title": title, "description": description,
            **{k: v for k, v in schema.items() if k not in ("title", "description")}}
