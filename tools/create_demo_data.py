"""Write PAVER's built-in demo: small synthetic nuScenes scenes.

    python tools/create_demo_data.py --out data/paver_demo [--seed 0] \\
        [--train-frames 4 4] [--val-frames 3 3]

Two training scenes of 4 keyframes and two validation scenes of 3 by
default, each with its own layout. What is written, and how, is documented
in :mod:`projects.paver.demo.nuscenes_writer`.
"""
import argparse
from typing import Optional, Sequence

from projects.paver.demo import generate_demo_scene


def main(argv: Optional[Sequence[str]] = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument(
        '--out', default='data/paver_demo', help='output nuScenes root')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument(
        '--train-frames',
        type=int,
        nargs='+',
        default=[4, 4],
        help='keyframes (2 Hz, 2..40) of each training scene, 1 to 8 scenes')
    parser.add_argument(
        '--val-frames',
        type=int,
        nargs='+',
        default=[3, 3],
        help='keyframes of each validation scene, 1 or 2 scenes')
    parser.add_argument(
        '--version', default='v1.0-mini', help='name of the table folder')
    parser.add_argument('--quiet', action='store_true')
    args = parser.parse_args(argv)
    return generate_demo_scene(
        args.out,
        args.seed,
        args.train_frames,
        args.val_frames,
        args.version,
        verbose=not args.quiet)


if __name__ == '__main__':
    main()
