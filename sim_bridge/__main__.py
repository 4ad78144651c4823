"""``python -m sim_bridge``: the same as ``manta sim``."""

import argparse
import sys

from sim_bridge import cli as sim


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_bridge", description=sim.__doc__)
    sim.add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return sim.run(args)
    except ValueError as exc:
        print(f"sim_bridge: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
