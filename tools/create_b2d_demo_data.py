"""Write PAVER's built-in Bench2Drive demo clip (raw Bench2Drive layout,
CARLA's left-handed convention) and, with --infos, its b2d_infos_*.pkl.

    python tools/create_b2d_demo_data.py --out data/paver_b2d_demo \\
        [--seed 0] [--num-frames 3] [--infos data/paver_b2d_demo/infos]

What is written, and how, is documented in
:mod:`projects.paver.demo.b2d_writer`; the infos come from PAVER's
converter (:mod:`projects.paver.dataset_converters.b2d_converter`), with
the clip in both the train and the val file.
"""
import argparse
from typing import Optional, Sequence

from projects.paver.dataset_converters.b2d_converter import convert_b2d
from projects.paver.demo.b2d_writer import CLIP, generate_b2d_demo_clip


def main(argv: Optional[Sequence[str]] = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument(
        '--out', default='data/paver_b2d_demo', help='output Bench2Drive root')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument(
        '--num-frames', type=int, default=3, help='frames at 10 Hz, 2..40')
    parser.add_argument(
        '--infos', default=None, help='also write b2d_infos_*.pkl here')
    parser.add_argument('--quiet', action='store_true')
    args = parser.parse_args(argv)
    meta = generate_b2d_demo_clip(
        args.out, args.seed, args.num_frames, verbose=not args.quiet)
    if args.infos:
        convert_b2d(
            args.out, args.infos, [CLIP], [CLIP], verbose=not args.quiet)
    return meta


if __name__ == '__main__':
    main()
