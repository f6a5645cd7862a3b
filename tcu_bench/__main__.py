"""``python -m tcu_bench`` = the ``tcu-bench`` console script (docs/DESIGN.md §7)."""

import sys

try:
    from tcu_bench.cli import main
except KeyboardInterrupt:  # Ctrl-C while Python starts: one line, as everywhere else
    print("tcu-bench: interrupted", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
