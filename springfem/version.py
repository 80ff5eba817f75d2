"""The version of springfem (recorded in results, VTU metadata and ``springfem --version``)."""

__version__ = "0.1.0"
