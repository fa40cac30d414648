"""``python -m study.reach ...`` (see :mod:`study.reach.cli`)."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
