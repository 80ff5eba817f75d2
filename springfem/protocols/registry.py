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

__all__ = ["PROTOCOLS", "protocol", "protocol_names"]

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
