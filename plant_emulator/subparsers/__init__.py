"""One module per ``plant-emulator`` command (cantools' ``subparsers/`` pattern): each has
``add_subparser(subparsers)``, which registers the command with ``func`` set to its run function.
Adding a command is one new module and one line in :data:`plant_emulator.cli.COMMANDS`."""
