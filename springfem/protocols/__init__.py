"""Protocols built on relax: shaping, bistability, continuation, hysteresis, bulk modulus.

Each protocol is a module (``springfem.protocols.shape``, ...), imported on first use.
"""

_MODULES = ("bistability", "bulk_modulus", "continuation", "hysteresis", "shape", "springback")


def __getattr__(name):
    if name in _MODULES:
        import importlib

        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
