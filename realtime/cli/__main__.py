"""`python -m learn2dance.realtime.cli` = `l2d`."""

import sys

from learn2dance.realtime.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
