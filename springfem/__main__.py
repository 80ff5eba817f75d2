"""``python -m springfem``: the command-line interface."""

import sys

from springfem.cli import main

sys.exit(main())
