"""Write the generated files from the schema, the model and the config files: config/sim.yaml,
the README's parameter reference, the robot description urdf/robosalmon.urdf and the Foxglove
layout config/foxglove/robosalmon.json. ``--check`` writes nothing and exits 1 when any is
stale.

    .venv/bin/python tools/generate_config.py [--check] [--config DIR]
"""

import argparse
import sys
from pathlib import Path

from robosalmon_ros.core.params import VehicleParams
from robosalmon_ros.core.servo import ServoParams
from robosalmon_ros.interface.reference import generated_files
from robosalmon_ros.interface.robot import urdf_text
from robosalmon_ros.live.layout import layout_json

REPO = Path(__file__).resolve().parent.parent


def all_generated(config: Path) -> dict[Path, str]:
    """Every generated file of the checkout whose config folder is ``config``."""
    return {**generated_files(config),
            config.parent / 'urdf' / 'robosalmon.urdf': urdf_text(VehicleParams(),
                                                                 ServoParams()),
            config / 'foxglove' / 'robosalmon.json': layout_json()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--check', action='store_true', help='only check; exit 1 when stale')
    parser.add_argument('--config', type=Path, default=REPO / 'config',
                        help='the config folder (its README.md beside it is updated too)')
    args = parser.parse_args()
    files = all_generated(args.config)
    stale = [path for path, text in files.items()
             if not path.is_file() or path.read_text(encoding='utf-8') != text]
    if args.check:
        for path in stale:
            print(f'stale: {path} (run tools/generate_config.py)', file=sys.stderr)
        return 1 if stale else 0
    for path in stale:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(files[path], encoding='utf-8')
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
