"""Write the generated files from the schema and the config files: config/sim.yaml and the
README's parameter reference. ``--check`` writes nothing and exits 1 when either is stale.

    .venv/bin/python tools/generate_config.py [--check]
"""

import argparse
import sys
from pathlib import Path

from robosalmon_ros.interface.config import load_defaults
from robosalmon_ros.interface.reference import replace_reference, sim_params_document

REPO = Path(__file__).resolve().parent.parent


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--check', action='store_true', help='only check; exit 1 when stale')
    parser.add_argument('--repo', type=Path, default=REPO, help='the checkout to write into')
    args = parser.parse_args()
    defaults = load_defaults()
    targets = {
        args.repo / 'config' / 'sim.yaml': sim_params_document(defaults),
        args.repo / 'README.md': replace_reference(
            (args.repo / 'README.md').read_text(encoding='utf-8'), defaults),
    }
    stale = [path for path, text in targets.items()
             if not path.is_file() or path.read_text(encoding='utf-8') != text]
    if args.check:
        for path in stale:
            print(f'stale: {path} (run tools/generate_config.py)', file=sys.stderr)
        return 1 if stale else 0
    for path in stale:
        path.write_text(targets[path], encoding='utf-8')
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
