"""``python -m needlebot`` is the ``needlebot`` console script."""

import sys

from needlebot.cli import main

sys.exit(main())
