"""Tables generated from nmr_env's declarations.

    python -m nmr_env layout [FILE]      the engine's layout (into FILE between its markers)
    python -m nmr_env observation        the observation table of the env's docstring
    python -m nmr_env warmup             compile (or load) the kernels a first user touches
    python -m nmr_env selftest           this machine's trajectories against the committed hashes
    python -m nmr_env prebuild [FILE]    the kernels compiled for shipping (nmr_env.prebuilt)
"""

from __future__ import annotations

import sys

from .layout import layout_table, write_layout_table
from .observation import observation_table


def main(argv: list[str]) -> None:
    if not argv or argv[0] not in ("layout", "observation", "warmup", "selftest", "prebuild"):
        raise SystemExit(__doc__)
    if argv[0] == "selftest":
        from .selftest import main as selftest

        raise SystemExit(selftest(argv[1:]))
    if argv[0] == "prebuild":
        from .prebuilt import main as prebuild

        raise SystemExit(prebuild(argv[1:]))
    if argv[0] == "warmup":
        from .warmup import warm_up

        warm_up()
    elif argv[0] == "observation":
        print(observation_table())
    elif len(argv) > 1:
        try:
            write_layout_table(argv[1])
        except (OSError, ValueError) as e:  # a file the user named: the message, not a traceback
            raise SystemExit(f"python -m nmr_env layout: {e}") from None
    else:
        print(layout_table())


if __name__ == "__main__":
    main(sys.argv[1:])
