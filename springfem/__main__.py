"""``python -m springfem``: the command-line interface."""

import sys

if __name__ == "__main__":
    try:
        from springfem.commands.cli import main

        status = main()
    except KeyboardInterrupt:  # Ctrl-C while the modules load: no traceback
        print("springfem: error: interrupted", file=sys.stderr)
        status = 130
    sys.exit(status)
