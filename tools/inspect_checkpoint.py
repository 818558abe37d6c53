"""A short human report of any checkpoint.

Usage::

    python tools/inspect_checkpoint.py FILE

Prints what the file is (a full PAVER pretraining checkpoint, an encoder
export from tools/export_encoder.py, a checkpoint with encoder keys but no
PAVER head such as VAD's, or neither), its top-level entries, a table of
tensors and parameters per group, the BEV size, encoder depth and feature
levels read from the shapes, the downstream target they match and how
complete the encoder is against it (missing / unexpected /
shape-mismatched / NaN-inf). Exit code 0 when the file could be read, 1
otherwise. Needs only torch and ``projects.paver`` importable (``pip
install -e .`` or ``PYTHONPATH`` at the repository root).
"""
import argparse
import sys
from typing import Optional, Sequence

from projects.paver.transfer import format_inspection, inspect_checkpoint


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description='Describe a checkpoint')
    parser.add_argument('checkpoint', help='checkpoint file (.pth)')
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(argv)
    try:
        info = inspect_checkpoint(args.checkpoint)
    except (FileNotFoundError, ValueError, RuntimeError) as e:
        print(
            f'inspect_checkpoint: cannot read {args.checkpoint}: {e}',
            file=sys.stderr)
        return 1
    print(format_inspection(args.checkpoint, info))
    return 0


if __name__ == '__main__':
    sys.exit(main())
