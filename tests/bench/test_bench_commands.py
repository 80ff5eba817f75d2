"""The benchmarks live behind ``springfem bench``; the commands in benchmarks/*.md parse.

Every benchmark is a module of :mod:`springfem.bench` registered in
:data:`springfem.commands.bench.BENCHMARKS`; ``benchmarks/`` keeps the tables and figures.
"""

from __future__ import annotations

import re
import shlex
import tomllib
from pathlib import Path

import pytest

from springfem.bench import precision
from springfem.commands.bench import BENCHMARKS
from springfem.commands.cli import _parser
from springfem.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]


def _documented_commands():
    """``springfem bench ...`` commands of the code blocks of benchmarks/*.md, as tokens."""
    out = []
    for md in sorted((ROOT / "benchmarks").glob("*.md")):
        lines, fenced = [], False
        for line in md.read_text(encoding="utf-8").splitlines():
            if line.startswith("```"):
                fenced = not fenced
            elif fenced or line.startswith("    "):
                lines.append(line.strip())
        text = "\n".join(lines).replace("\\\n", " ")
        for line in text.splitlines():
            tokens = shlex.split(line, comments=True)
            while tokens and re.fullmatch(r"[A-Z_]+=\S*", tokens[0]):  # VAR=value prefixes
                tokens.pop(0)
            if tokens[:2] == ["springfem", "bench"]:
                out.append((md.name, tokens[1:]))
    return out


def test_benchmarks_folder_holds_no_code():
    assert not list((ROOT / "benchmarks").rglob("*.py"))


def test_every_benchmark_module_exists_and_has_add_arguments_and_run():
    import importlib

    for name, (module, _) in BENCHMARKS.items():
        mod = importlib.import_module(module)
        assert callable(mod.add_arguments) and callable(mod.run), name


def test_documented_commands_parse():
    commands = _documented_commands()
    # RELAX, PRECISION, SCALING, FIDELITY and STABILITY show their commands in code blocks
    assert {md for md, _ in commands} >= {"RELAX.md", "PRECISION.md", "SCALING.md",
                                           "FIDELITY.md", "STABILITY.md"}
    parser = _parser()
    for md, tokens in commands:
        try:
            args = parser.parse_args(tokens)
        except SystemExit:  # argparse has printed why
            pytest.fail(f"{md}: `springfem {' '.join(tokens)}` does not parse")
        assert args.benchmark in BENCHMARKS
        for scene in getattr(args, "scenes", []) or []:  # precision: files or packaged names
            assert Path(scene).is_file() or scene in precision.packaged_scenes(), (md, scene)


def test_packaged_scenes_are_valid_scenes_and_ship_with_the_package():
    names = precision.packaged_scenes()
    assert set(precision.DEFAULT_SCENES) | set(precision.QUICK_SCENES) <= set(names)
    for name in names:
        load_scene(precision.packaged_scene(name))  # raises SceneError if invalid
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    globs = data["package-data"]["springfem.bench"]
    shipped = {p.name for g in globs for p in (ROOT / "springfem" / "bench").glob(g)}
    assert shipped == {f"{n}.toml" for n in names}
