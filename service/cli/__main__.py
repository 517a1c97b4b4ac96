"""``python -m service.cli``: the `grasp` command without its console script (tests, the launcher)."""

import sys

from service.cli import main

sys.exit(main())
