"""``python -m tcu_service`` = the ``tcu-service`` console script (docs/DESIGN.md §7)."""

import sys

try:
    from tcu_service.cli import main
except KeyboardInterrupt:  # Ctrl-C while Python starts: one line, as everywhere else
    print("tcu-service: interrupted", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
