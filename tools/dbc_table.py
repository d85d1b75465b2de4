#!/usr/bin/env python3
"""Print the CAN message table from the DBC, or check/rewrite the README region holding it.

    python tools/dbc_table.py                  # print the markdown table
    python tools/dbc_table.py --check README.md  # exit 1 if the README region is stale
    python tools/dbc_table.py --write README.md  # rewrite the README region
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lcacc_ecu.can.table import region_up_to_date, render_table, replace_region


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--check", metavar="FILE", help="exit 1 if FILE's table region is stale")
    group.add_argument("--write", metavar="FILE", help="rewrite FILE's table region")
    args = parser.parse_args(argv)
    try:
        if args.check:
            if region_up_to_date(Path(args.check).read_text(encoding="utf-8")):
                return 0
            print(f"{args.check}: message table out of date; run "
                  f"python tools/dbc_table.py --write {args.check}", file=sys.stderr)
            return 1
        if args.write:
            path = Path(args.write)
            path.write_text(replace_region(path.read_text(encoding="utf-8"), render_table()),
                            encoding="utf-8")
            return 0
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(render_table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
