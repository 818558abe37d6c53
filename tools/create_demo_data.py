"""Write PAVER's built-in demo scene, a small synthetic nuScenes scene.

    python tools/create_demo_data.py --out data/paver_demo [--seed 0] \\
        [--num-frames 10]

What is written, and how, is documented in
:mod:`projects.paver.demo.nuscenes_writer`.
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
        '--num-frames', type=int, default=10, help='keyframes at 2 Hz, 2..40')
    parser.add_argument(
        '--version', default='v1.0-mini', help='name of the table folder')
    parser.add_argument('--quiet', action='store_true')
    args = parser.parse_args(argv)
    return generate_demo_scene(
        args.out,
        args.seed,
        args.num_frames,
        args.version,
        verbose=not args.quiet)


if __name__ == '__main__':
    main()
