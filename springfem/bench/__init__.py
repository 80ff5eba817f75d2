"""Benchmarks behind ``springfem bench``: each module has ``add_arguments`` and ``run``."""
