"""The CI's own lists stay true to the tests they name."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_vcan_list_names_every_file_with_vcan_cases():
    # .ci/run runs only the listed files under qemu: a vcan case elsewhere would never run anywhere.
    listed = {line.strip() for line in (ROOT / ".ci/vcan-tests.txt").read_text().splitlines()
              if line.strip() and not line.startswith("#")}
    marked = {str(p.relative_to(ROOT)) for p in (ROOT / "tests").rglob("test_*.py")
              if re.search(r"mark\.vcan\b", p.read_text())}
    assert marked, "no test marks a case vcan: the pattern no longer matches how tests mark them"
    assert listed == marked, f"add to .ci/vcan-tests.txt: {sorted(marked - listed)}; remove: {sorted(listed - marked)}"


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return [line.strip() for line in text.splitlines() if line.strip().startswith("python3 -m venv .venv")]


def test_ci_runs_the_readme_test_command_exactly():
    # the README's two commands are what users run and what CI runs: one installs and runs the
    # default test, one installs and runs the tests
    commands = _readme_commands()
    assert len(commands) == 2, commands
    run, tests = commands
    assert run.endswith(".venv/bin/rths run") and tests.endswith(".venv/bin/python -m pytest")
    ci = (ROOT / ".ci/run").read_text()
    assert f"TEST_CMD='{tests}'" in ci


def test_the_readme_reads_in_five_minutes_and_its_links_resolve():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    links = re.findall(r"\]\(((?!https?:)[^)#]+)\)", text)
    assert links
    missing = [link for link in links if not (ROOT / link).exists()]
    assert not missing, missing
