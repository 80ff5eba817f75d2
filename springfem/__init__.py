"""springfem."""
