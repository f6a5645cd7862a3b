"""One module per ``tcu-bench`` command (cantools' ``subparsers/`` pattern): each has
``add_subparser(subparsers)``, which registers the command with ``func`` set to its run function.
Adding a command is one new module and one line in :data:`tcu_bench.cli.COMMANDS`.
"""
