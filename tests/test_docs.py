"""Every Python block of README.md and docs/*.md runs as written, from a fresh interpreter."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def _blocks():
    for path in DOCS:
        for i, code in enumerate(BLOCK.findall(path.read_text())):
            yield pytest.param(code, id=f"{path.relative_to(ROOT)}#{i}")


@pytest.mark.slow
@pytest.mark.parametrize("code", list(_blocks()))
def test_python_block_runs(code, tmp_path):
    # A fresh interpreter in a copy of the clone's sample files, as a reader pasting the
    # block at the top of a clone would have: nothing imported yet, nothing written there.
    for folder in ("examples", "meshes"):
        shutil.copytree(ROOT / folder, tmp_path / folder)
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_the_docs_have_python_blocks():
    assert len(list(_blocks())) >= 1
