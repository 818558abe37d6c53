"""Check that an encoder export fits a downstream model's own config.

Usage::

    python tools/check_downstream.py EXPORT.pth DOWNSTREAM_CONFIG.py

Reads the downstream's mmcv-1.x Python config (its ``_base_`` files
resolved inside the downstream repository, without mmcv 1.x or the
downstream's plugin code), prints one table (field, pretrained value,
downstream value, verdict) and checks the export's keys and shapes against
the encoder that config builds. Exit code 0 when everything that changes
the transferred numbers agrees (rows that do not, such as ``frozen_stages``
or dropout, only warn); 1 naming each mismatch, or when a file cannot be
read. See :mod:`projects.paver.transfer.downstream_check`.
"""
import argparse
import sys
from typing import Optional, Sequence

from projects.paver.transfer.downstream_check import (check_downstream,
                                                      format_downstream_check)


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description='Check an encoder export against a downstream config')
    parser.add_argument('export', help='file from tools/export_encoder.py')
    parser.add_argument('config', help="the downstream model's config .py")
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(argv)
    try:
        result = check_downstream(args.export, args.config)
    except (FileNotFoundError, ValueError) as e:
        print(f'check_downstream: {e}', file=sys.stderr)
        return 1
    print(format_downstream_check(args.export, args.config, result))
    return 0 if result['ok'] else 1


if __name__ == '__main__':
    sys.exit(main())
