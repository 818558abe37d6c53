"""Convert a nuScenes root into VAD-format info files (nuscenes-devkit).

    python tools/create_data.py --root data/nuscenes \\
        --version v1.0-trainval --out-dir data/nuscenes \\
        [--can-bus data] [--split auto|official|all]

The info layout, the splits and where the CAN bus expansion is looked for
are documented in
:mod:`projects.paver.dataset_converters.vad_nuscenes_converter`.
"""
import argparse
import os.path as osp
from typing import Optional, Sequence, Tuple

from projects.paver.dataset_converters import convert_nuscenes


def main(argv: Optional[Sequence[str]] = None) -> Tuple[str, str]:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument(
        '--root',
        required=True,
        help='nuScenes root (holds <version>/, samples/)')
    parser.add_argument(
        '--version',
        default='v1.0-trainval',
        help='e.g. v1.0-mini, v1.0-trainval')
    parser.add_argument('--out-dir', required=True)
    parser.add_argument(
        '--can-bus',
        default=None,
        help='folder holding can_bus/ (default: --root, then '
        'its parent)')
    parser.add_argument(
        '--no-can-bus',
        action='store_true',
        help='ignore any CAN bus expansion')
    parser.add_argument(
        '--split', choices=('auto', 'official', 'all'), default='auto')
    parser.add_argument('--info-prefix', default='vad_nuscenes')
    parser.add_argument('--max-sweeps', type=int, default=10)
    parser.add_argument('--quiet', action='store_true')
    args = parser.parse_args(argv)
    if args.no_can_bus:
        can_roots = []
    elif args.can_bus is not None:
        can_roots = [args.can_bus]
    else:
        can_roots = [args.root, osp.dirname(osp.abspath(args.root))]
    return convert_nuscenes(
        args.root,
        args.version,
        args.out_dir,
        can_roots,
        args.split,
        args.info_prefix,
        args.max_sweeps,
        verbose=not args.quiet)


if __name__ == '__main__':
    main()
