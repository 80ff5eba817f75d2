"""``python -m springfem``: the command-line interface."""

import sys

from springfem.cli import main

if __name__ == "__main__":
    sys.exit(main())
