"""No promise of a duration in what users read (README, docs, examples, help strings and
docstrings): how long a run takes depends on the machine, so the text gives counts instead
(sheets, seeds, steps, relaxations). Recorded measurements (``wall time 18.5 s`` of a
generated report, a benchmark's table) name their run and are not promises."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FILES = [ROOT / "README.md", ROOT / "Makefile", *sorted((ROOT / "docs").glob("*.md")),
         *sorted((ROOT / "examples").glob("*.toml")),
         *sorted((ROOT / "springfem").rglob("*.py"))]
PROMISE = re.compile(r"a few seconds|several minutes|tens of minutes|\bin (about|under) \d"
                     r"|\(about \d+(\.\d+)? ?s\)|about \d+(\.\d+)? ?(s|seconds|minutes)\b"
                     r"|\d+ s budget|takes hours", re.I)


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_duration_is_promised(path):
    text = path.read_text()
    found = [m.group(0) for m in PROMISE.finditer(text)]
    assert not found, f"{path.relative_to(ROOT)}: {found}"


def test_the_pattern_finds_the_old_wordings():
    for old in ("a few seconds each", "a small, quick version (about 20 s)",
                "with a 20 s budget", "in about 80 s on 2 cores", "takes tens of minutes",
                "slow (about 2 minutes)"):
        assert PROMISE.search(old), old
