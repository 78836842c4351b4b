"""``python -m training.readme_tables [FILE ...] [--check]``: the command of :mod:`training.reports.readme_tables`."""

from __future__ import annotations

import sys

from .reports.readme_tables import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
