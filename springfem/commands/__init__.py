"""Sub-commands of the ``springfem`` command line beyond ``run`` and ``demo``.

Each module here has ``add_parser(subparsers)`` and ``main(args) -> int``; they are listed in
:data:`springfem.commands.cli.COMMANDS`.
"""
