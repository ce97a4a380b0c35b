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
