#!/usr/bin/env python3
"""Print docs/can.md's worked example frames from the DBC, or check/rewrite the page's region.

    python tools/can_examples.py                        # print the examples
    python tools/can_examples.py --check docs/can.md    # exit 1 if the region is stale
    python tools/can_examples.py --write docs/can.md    # rewrite the region
"""

from __future__ import annotations

from region_tool import region_main

from lcacc_ecu.can.examples import region_up_to_date, render_examples, replace_region


def main(argv: list[str] | None = None) -> int:
    return region_main(__doc__ or "", "tools/can_examples.py", "example frames",
                       render_examples, region_up_to_date, replace_region, argv)


if __name__ == "__main__":
    raise SystemExit(main())
