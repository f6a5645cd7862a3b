import sys

from tcu_diag.cli import main

sys.exit(main())
