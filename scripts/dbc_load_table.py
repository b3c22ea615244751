#!/usr/bin/env python3
"""How every DBC file of a directory loads in estimatord: strictly, leniently, after repairs, or not at all.

For the whole opendbc project (its checked-in DBCs; tests/data/opendbc holds a copy of one commit's):

    git clone https://github.com/commaai/opendbc /tmp/opendbc
    PYTHONPATH=. .venv/bin/python scripts/dbc_load_table.py /tmp/opendbc/opendbc/dbc

Exit status 1 if any file is refused.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from estimatord.io.dbc_survey import counts, format_table, survey


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("directory", type=Path, help="directory of .dbc files (not searched recursively)")
    args = ap.parse_args()
    paths = sorted(args.directory.glob("*.dbc"))
    if not paths:
        print(f"no .dbc files in {args.directory}", file=sys.stderr)
        return 2
    rows = survey(paths)
    print(format_table(rows))
    return 1 if counts(rows)["refused"] else 0


if __name__ == "__main__":
    sys.exit(main())
