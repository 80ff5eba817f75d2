"""Benchmarks behind ``springfem bench``: each module has ``add_arguments`` and ``run``."""

import argparse

__all__ = ["script"]


def script(module, argv=None):
    """Run a benchmark module as ``python -m springfem.bench.NAME [options]``.

    The benchmarks that measure each size in a fresh process (so that its peak memory is its
    own) start themselves this way.

    Parameters
    ----------
    module : module
        A benchmark module (``add_arguments(parser)``, ``run(args) -> int``).
    argv : list of str, optional
        Default ``sys.argv[1:]``.
    """
    parser = argparse.ArgumentParser(description=module.__doc__.splitlines()[0])
    module.add_arguments(parser)
    return module.run(parser.parse_args(argv))
