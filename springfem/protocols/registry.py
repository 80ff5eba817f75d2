"""The protocols a scene can name: ``[protocol] type`` -> the module that runs it.

Adding a protocol is adding its module (see :mod:`springfem.protocols`) and one entry here.

Examples
--------
>>> protocol_names()[:3]
('bistability', 'bulk-modulus', 'continuation')
>>> protocol("shape").KEYS["angle"]
4.71238898038469
"""

from springfem.protocols import (
    bistability,
    bulk_modulus,
    continuation,
    flip,
    hysteresis,
    modes,
    relax,
    shape,
    springback,
)
from springfem.protocols.work import FEW

__all__ = ["PROTOCOLS", "protocol", "protocol_names", "protocol_work"]

_MODULES = (bistability, bulk_modulus, continuation, flip, hysteresis, modes, relax, shape,
            springback)

#: ``[protocol] type`` -> protocol module, sorted by name.
PROTOCOLS = {module.NAME: module for module in sorted(_MODULES, key=lambda m: m.NAME)}


def protocol_names():
    """The values of ``[protocol] type``, sorted."""
    return tuple(PROTOCOLS)


def protocol(name):
    """The module of protocol ``name`` (``NAME``, ``KEYS``, ``resolve``, ``run``, ``summary``)."""
    return PROTOCOLS[name]


def protocol_work(scene, n_nodes):
    """The :class:`~springfem.protocols.work.Work` of a resolved scene's protocol.

    Parameters
    ----------
    scene : Scene
    n_nodes : int
        Nodes of the sheet.
    """
    p = scene["protocol"]
    module = PROTOCOLS[p["type"]]
    return module.work(p, n_nodes) if hasattr(module, "work") else FEW
