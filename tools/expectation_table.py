#!/usr/bin/env python3
"""Print the expectation-kind table from the judge's registry, or check/rewrite the docs region.

    python tools/expectation_table.py                          # print the markdown table
    python tools/expectation_table.py --check docs/scenarios.md  # exit 1 if the region is stale
    python tools/expectation_table.py --write docs/scenarios.md  # rewrite the region
"""

from __future__ import annotations

from region_tool import region_main

from hil.judge.expectations import KINDS  # noqa: F401  (registers every kind)
from hil.judge.registry import region_up_to_date, render_table, replace_region


def main(argv: list[str] | None = None) -> int:
    return region_main(__doc__ or "", "tools/expectation_table.py", "expectation table",
                       render_table, region_up_to_date, replace_region, argv)


if __name__ == "__main__":
    raise SystemExit(main())
