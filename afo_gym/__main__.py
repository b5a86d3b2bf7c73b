"""``python -m afo_gym <command>``: the same as ``afo-gym <command>``."""

import sys

from afo_gym.cli import main

if __name__ == "__main__":
    sys.exit(main())
