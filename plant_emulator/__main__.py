"""``python -m plant_emulator`` = the ``plant-emulator`` console script."""

import sys

from .cli import main

sys.exit(main())
