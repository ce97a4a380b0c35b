"""``rths schema``: the JSON Schema of test definitions, campaign files or emulator configurations,
for an editor that completes and checks TOML (Taplo, Even Better TOML): :mod:`rths.config.schema`."""

from __future__ import annotations

import json

from rths.cli.common import check_output, written


def register(sub) -> None:
    from rths.config.schema import KINDS

    p = sub.add_parser(
        "schema", help="write the JSON Schema of test definitions (or campaign / emulator files) for an editor",
        description="Print (or write with --out) the JSON Schema, Draft 4, of one kind of rths file, generated from "
                    "the model rths validates it with. Point an editor at it with a first line "
                    "'#:schema ./rths-test.schema.json' in the TOML file (Taplo, Even Better TOML): it then "
                    "completes the sections and fields and marks a misspelled field or a value out of range. Kinds: "
                    + "; ".join(f"{k}: {what}" for k, (_, _, what) in KINDS.items()) + ".")
    p.add_argument("kind", nargs="?", default="test", choices=list(KINDS), help="which file (default: %(default)s)")
    p.add_argument("--out", metavar="FILE.json", help="write the schema here instead of printing it")
    p.set_defaults(func=run)


def run(args) -> int:
    from rths.config.schema import json_schema

    out = check_output(args.out, "--out")
    text = json.dumps(json_schema(args.kind), indent=2) + "\n"
    if out is None:
        print(text, end="")
        return 0
    out.write_text(text)
    written(out)
    return 0
