#!/usr/bin/env python3
"""Print the expectation-kind table from the judge's registry, or check/rewrite the docs region.

    python tools/expectation_table.py                          # print the markdown table
    python tools/expectation_table.py --check docs/scenarios.md  # exit 1 if the region is stale
    python tools/expectation_table.py --write docs/scenarios.md  # rewrite the region
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.judge.expectations import KINDS  # noqa: F401  (registers every kind)
from hil.judge.registry import region_up_to_date, render_table, replace_region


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
            print(f"{args.check}: expectation table out of date; run "
                  f"python tools/expectation_table.py --write {args.check}", file=sys.stderr)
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
