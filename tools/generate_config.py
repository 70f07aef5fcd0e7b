"""Write the generated files from the schema and the config files: config/sim.yaml and the
README's parameter reference. ``--check`` writes nothing and exits 1 when either is stale.

    .venv/bin/python tools/generate_config.py [--check] [--config DIR]
"""

import argparse
import sys
from pathlib import Path

from robosalmon_ros.interface.reference import stale_files, write_generated

REPO = Path(__file__).resolve().parent.parent


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--check', action='store_true', help='only check; exit 1 when stale')
    parser.add_argument('--config', type=Path, default=REPO / 'config',
                        help='the config folder (its README.md beside it is updated too)')
    args = parser.parse_args()
    if args.check:
        stale = stale_files(args.config)
        for path in stale:
            print(f'stale: {path} (run tools/generate_config.py)', file=sys.stderr)
        return 1 if stale else 0
    for path in write_generated(args.config):
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
