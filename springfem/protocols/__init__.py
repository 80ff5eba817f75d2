"""Protocols built on relax: one module per protocol, each describing its own scene part.

A protocol module (``springfem.protocols.shape``, ...) declares:

- ``NAME``: the value of ``[protocol] type``;
- ``KEYS``: its ``[protocol]`` keys and their defaults (None: none or automatic);
- ``resolve(table)``: those keys checked (with :mod:`~springfem.protocols.checks`),
  defaults filled in (a dict);
- ``check(scene, n_nodes)`` (optional): rules across tables, node indices;
- ``run(scene, callback=None, out_dir=None, checkpoint=None)``: the run of a resolved scene,
  a :class:`springfem.protocols.base.Outcome`, built from the kit of
  :mod:`~springfem.protocols.base`;
- ``summary(scene, result)``: the lines ``springfem run`` prints;
- optionally ``METHOD`` (the default ``[solver] method``, else ``"newton"``), ``SERIES``
  (True: writes a PVD series), ``PERIODIC`` (True: runs periodic cells), ``VIEW`` (the
  PNG view) and ``RENAMED`` (old key -> the message naming its new spelling).

:mod:`~springfem.protocols.registry` lists them; :mod:`springfem.scene`, above, resolves
and runs scenes through it. Adding a protocol is adding its module, one registry entry and
its documentation in ``docs/scenes.md``. The goal surfaces of shaping are in
:mod:`~springfem.protocols.goals`, eta in :mod:`~springfem.protocols.eta`. Hysteresis,
springback and continuation run step by step on one driver,
:mod:`~springfem.protocols.stepwise` (checkpoint, steps, series, summary).
"""

from springfem.protocols.registry import PROTOCOLS, protocol, protocol_names

__all__ = ["PROTOCOLS", "protocol", "protocol_names"]
