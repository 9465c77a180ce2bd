#!/usr/bin/env python
"""Aggregate a multi-seed sweep: ``python tools/aggregate.py SWEEP_DIR`` (the same as ``uav-snn-aggregate``).

Writes SWEEP_DIR/aggregate.md, aggregate.csv and aggregate_curves.png; see uav_snn_rl/reporting/aggregate.py.
"""

import sys

from uav_snn_rl.reporting.aggregate import main

if __name__ == "__main__":
    sys.exit(main())
