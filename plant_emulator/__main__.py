"""``python -m plant_emulator`` = the ``plant-emulator`` console script (docs/DESIGN.md §7)."""

import sys

try:
    from plant_emulator.cli import main
except KeyboardInterrupt:  # Ctrl-C while Python starts: one line, as everywhere else
    print("plant-emulator: interrupted", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
