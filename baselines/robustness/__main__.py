"""``python -m baselines.robustness``: the command line of the robustness study."""

import sys

from .run import main

if __name__ == "__main__":
    sys.exit(main())
