"""Protocols built on relax: one module per protocol, each describing its own scene part.

Each protocol is a module (``springfem.protocols.shape``, ...), imported on first use. A
module that a scene can name declares:

- ``NAME``: the value of ``[protocol] type``;
- ``KEYS``: its ``[protocol]`` keys and their defaults (None: none or automatic);
- ``resolve(table)``: those keys checked, defaults filled in (a dict);
- ``check(scene, n_nodes)`` (optional): rules across tables, node indices;
- ``run(scene, callback=None, out_dir=None, checkpoint=None)``: the run of a resolved scene,
  a :class:`springfem.scene.build.Outcome`;
- ``summary(scene, result)``: the lines ``springfem run`` prints;
- optionally ``METHOD`` (the default ``[solver] method``, else ``"newton"``), ``SERIES``
  (True: writes a PVD series), ``PERIODIC`` (True: runs periodic cells), ``VIEW`` (the
  PNG view) and ``RENAMED`` (old key -> the message naming its new spelling).

:mod:`springfem.scene` finds them all: adding a protocol is adding its module (and its
documentation in ``docs/scenes.md``).
"""

import importlib
import pkgutil


def __getattr__(name):
    if any(info.name == name for info in pkgutil.iter_modules(__path__)):
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
