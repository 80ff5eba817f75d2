"""Scenes: a whole springfem run described by a TOML file or the same structure as a dict.

A scene has the tables ``[lattice]``, ``[energy]``, ``[start]``, ``[constraints]``, ``[loads]``,
``[solver]``, ``[protocol]`` and ``[output]``; every key and its default is documented in
``docs/scenes.md``. :func:`load_scene` validates a scene and fills in the defaults, once:
the other functions take the resolved :class:`Scene` as it is (and resolve a path or a
plain dict first).

- :func:`load_scene` -> the fully resolved scene (a plain nested dict, TOML-able);
- :func:`build_lattice` -> the declared :class:`~springfem.lattices.Lattice`;
- :func:`build` -> ``(lattice, model, constraints, x0)``, ready for :func:`springfem.relax`;
- :func:`relax_options` -> the keyword arguments of :func:`springfem.relax` that every
  relaxation of the scene takes;
- :func:`run_scene` -> the JSON-able result of the scene's protocol, writing the outputs
  that the scene asks for.

The parts: :mod:`~springfem.scene.schema` (per-table resolution; the ``[protocol]`` table
is resolved by the protocol module of :mod:`springfem.protocols` it names),
:mod:`~springfem.scene.parts` (lattice, model, start, solver options of any scene),
:mod:`~springfem.scene.run` (the run and its outputs) and :mod:`~springfem.scene.toml` (TOML
text). The value checks and the build kit that the protocols use sit below, in
:mod:`springfem.protocols.checks` and :mod:`springfem.protocols.base`.

Invalid scenes raise :class:`SceneError` (a ``ValueError``) whose message starts with the
offending key, e.g. ``[lattice] rows: expected an integer >= 2, got 'eight'``.

Examples
--------
>>> scene = load_scene({"lattice": {"type": "equilateral", "rows": 4, "cols": 4}})
>>> scene["solver"]["method"], scene["energy"]["bending"], scene["output"]["vtu"]
('newton', 'none', None)
>>> result = run_scene(scene)
>>> result["converged"], result["n_nodes"], result["energy"] < 1e-20
(True, 16, True)
>>> load_scene({"lattice": {"colums": 4}})
Traceback (most recent call last):
...
springfem.errors.SceneError: [lattice] colums: unknown key (did you mean 'cols'?)
"""

from springfem.energy.terms import C_DEFAULT, K_THETA_DEFAULT
from springfem.errors import SceneError
from springfem.protocols.base import summary_head
from springfem.scene.parts import bending_options, build, build_lattice, relax_options
from springfem.scene.run import check_outputs, output_paths, run_scene
from springfem.scene.schema import (
    LATTICE_TYPES,
    TABLES,
    Scene,
    load_scene,
    protocol,
    protocol_names,
    read_toml,
)
from springfem.scene.toml import dumps_scene, dumps_toml

__all__ = ["SceneError", "Scene", "load_scene", "build_lattice", "build", "run_scene",
           "relax_options", "bending_options", "dumps_scene", "dumps_toml", "read_toml",
           "protocol", "protocol_names", "summary_head", "check_outputs", "output_paths",
           "TABLES", "LATTICE_TYPES", "C_DEFAULT", "K_THETA_DEFAULT"]
