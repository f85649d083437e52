"""``python -m platoonlc``: the command line, as the ``platoonlc`` console script."""

import sys

from platoonlc.cli import main

sys.exit(main())
