"""``rths controllers``: the outer-loop controllers, and one controller's options."""

from __future__ import annotations

import inspect

from rths.errors import UserError, did_you_mean


def register(sub) -> None:
    p = sub.add_parser("controllers", help="list the outer-loop actuator controllers (or one controller's options)",
                       description="List every registered controller with a one-line description; with a NAME, "
                                   "show that controller's description and its options (--option KEY=VALUE).")
    p.add_argument("name", nargs="?", help="a controller to describe")
    p.set_defaults(func=run)


def run(args) -> int:
    from rths.controllers.base import CONTROLLERS, available

    names = available()
    if args.name:
        if args.name not in names:
            raise UserError(f"unknown controller {args.name!r}{did_you_mean(args.name, names)}; choose one of: "
                            f"{', '.join(names)}")
        return _describe(CONTROLLERS[args.name])
    width = max(map(len, names))
    for name, desc in names.items():
        model = "  [designed from an identified model]" if CONTROLLERS[name].needs_model else ""
        batch = "  [steps a batch of runs]" if CONTROLLERS[name].batchable else ""
        print(f"{name:<{width}}  {desc}{model}{batch}")
    serial = [n for n in names if not CONTROLLERS[n].batchable]
    print("\n[steps a batch of runs]: campaigns and `rths benchmark vrths --perturbed N` run its plants in one "
          "batched loop" + (f"; the others ({', '.join(serial)}) run one plant after another" if serial else ""))
    return 0


def _describe(cls) -> int:
    print(f"{cls.name}: {cls.description}")
    print("steps a batch of runs (campaigns run its plants in one loop)" if cls.batchable
          else "runs one plant after another (no batched form)")
    if cls.needs_model:
        print("designed from an identified model (--model FILE, or identified first)")
    params = [p for n, p in inspect.signature(cls.__init__).parameters.items() if n not in ("self", "dt", "model")]
    if not params:
        print("options: none")
        return 0
    print("options (--option KEY=VALUE):")
    for p in params:
        default = "" if p.default is inspect.Parameter.empty else f" = {p.default!r}"
        print(f"  {p.name}{default}")
    doc = inspect.getdoc(cls) or ""
    if "Parameters" in doc:
        print()
        print(doc[doc.index("Parameters"):].split("\n\n\n")[0])
    return 0
