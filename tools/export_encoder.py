"""Export the transferable BEV encoder of a PAVER checkpoint for a
downstream model.

Usage::

    python tools/export_encoder.py work_dirs/paver_vad-tiny/epoch_20.pth \\
        --out checkpoints/paver_vad-tiny_encoder.pth [--target vad-tiny]

Writes ``{'state_dict': {name: tensor}, 'meta': {built-in values}}`` with
exactly the target's encoder keys, refusing (exit code 1, offending keys and
shapes listed) a missing or unexpected key, a shape that differs from the
target, or a NaN/inf tensor; see :mod:`projects.paver.transfer.export`.

Needs ``projects.paver`` importable (``pip install -e .`` or ``PYTHONPATH``
at the repository root), and only torch: it runs in the downstream's
environment too.
"""
import argparse
import sys
from typing import Optional, Sequence

from projects.paver.transfer import TARGETS, export_encoder


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description='Export the PAVER BEV encoder for a downstream model')
    parser.add_argument('checkpoint', help='PAVER checkpoint (.pth)')
    parser.add_argument('--out', required=True, help='output file')
    parser.add_argument(
        '--target',
        choices=sorted(TARGETS),
        help='downstream model; inferred from the shapes when left out, '
        'checked when given')
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(argv)
    try:
        export_encoder(args.checkpoint, args.out, args.target)
    except (FileNotFoundError, ValueError) as e:
        print(f'export_encoder: refused: {e}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
