"""``python -m tcu_bench`` = ``tcu-bench``."""

import sys

from .cli import main

sys.exit(main())
