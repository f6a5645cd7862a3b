"""``python -m tcu_service`` = ``tcu-service``."""

import sys

from tcu_service.cli import main

sys.exit(main())
