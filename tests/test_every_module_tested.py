"""Every module of rths has a test module that imports it (CONTRIBUTING: a test for every module).

A module counts as tested when some file under ``tests/`` imports it by name (``import rths.x.y``,
``from rths.x import y``, ``from rths.x.y import name``), at module level or inside a test; a
command module ``rths.cli.X`` also when a test runs ``rths X`` (``main(["X", ...])`` or
``[sys.executable, "-m", "rths", "X", ...]``; ``--help`` alone is not a test).  A package whose
``__init__`` is only its docstring (a map of its modules) needs no test.  Run this file as a
script (``python tests/test_every_module_tested.py``) to list the modules no test imports.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"
#: folders of the repository that are not the package
NOT_PACKAGE = {"tests", "bench", "examples", "docs", ".ci", ".venv", "build", "rths.egg-info"}
#: modules that need no test module of their own, with the reason
EXEMPT = {
    "rths": "the package's map and its version string",
    "rths.__main__": "`python -m rths` calls rths.cli.main, which the CLI tests run as a process",
}
#: modules still without a test, as the structure issue found them; each must still be untested
#: (write its test, then drop it here): this list only shrinks
PENDING: set[str] = {
    "rths.experiments.multi_actuator_plots",
    "rths.sites.distributed.coordinator",
    "rths.sites.distributed.experimental",
}
#: ``main(["X", ...])`` or ``"rths", "X"``: a test runs the command X
_RUNS_COMMAND = re.compile(r'(?:main\(\[|"rths",\s*)"([a-z][\w-]*)"(?!,\s*"--help")')


def package_modules() -> set[str]:
    """Every module of the package, by dotted name (a package by its own name), less the packages
    whose ``__init__`` is only a docstring."""
    mods = set()
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT)
        if rel.parts[0] in NOT_PACKAGE or rel.parts[0].startswith("."):
            continue
        body = ast.parse(path.read_text()).body
        if path.name == "__init__.py" and all(isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)
                                              for n in body):
            continue
        mods.add(".".join(("rths",) + rel.with_suffix("").parts).removesuffix(".__init__"))
    return mods


def imported_by_tests(mods: set[str]) -> set[str]:
    """The modules of ``mods`` that some test file imports."""
    seen = set()
    for path in TESTS.rglob("*.py"):
        text = path.read_text()
        seen.update(m for m in (f"rths.cli.{c}" for c in _RUNS_COMMAND.findall(text)) if m in mods)
        for node in ast.walk(ast.parse(text, str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            seen.update(n for n in names if n in mods)
    return seen


def untested() -> list[str]:
    mods = package_modules()
    return sorted(mods - imported_by_tests(mods) - set(EXEMPT))


def test_every_module_is_imported_by_a_test():
    missing = set(untested())
    new = sorted(missing - PENDING)
    assert not new, ("modules no test imports; write a test for each (closed forms, an independent "
                     "library, real parts):\n  " + "\n  ".join(new))
    assert PENDING <= missing, f"tested now, drop them from PENDING: {sorted(PENDING - missing)}"


def test_the_exemptions_are_modules():
    mods = package_modules()
    assert set(EXEMPT) <= mods, f"gone from the package, drop them from EXEMPT: {sorted(set(EXEMPT) - mods)}"


if __name__ == "__main__":
    missing = untested()
    print("\n".join(missing) if missing else "every module is imported by a test")
    sys.exit(1 if missing else 0)
