"""``python -m biris.cli``."""

import sys

from biris.cli import main

sys.exit(main())
