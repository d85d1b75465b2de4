#!/usr/bin/env python3
"""Print the CAN message table from the DBC, or check/rewrite the README region holding it.

    python tools/dbc_table.py                  # print the markdown table
    python tools/dbc_table.py --check README.md  # exit 1 if the README region is stale
    python tools/dbc_table.py --write README.md  # rewrite the README region
"""

from __future__ import annotations

from region_tool import region_main

from lcacc_ecu.can.table import region_up_to_date, render_table, replace_region


def main(argv: list[str] | None = None) -> int:
    return region_main(__doc__ or "", "tools/dbc_table.py", "message table", render_table,
                       region_up_to_date, replace_region, argv)


if __name__ == "__main__":
    raise SystemExit(main())
