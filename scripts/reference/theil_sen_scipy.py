"""Reference for host/src/annotate/tracklets.rs::theil_sen: scipy.stats.theilslopes.

The tracklet outlier gate fits a Theil-Sen line per window: slope = median of the pairwise
slopes over pairs with distinct times, intercept = median(y - slope * t), which is
scipy's `theilslopes(y, t, method="joint")`. This script writes series with outliers,
repeated times and few points, and scipy's answers, to
host/tests/fixtures/theil_sen_scipy.json.

Run: .venv/bin/python scripts/reference/theil_sen_scipy.py
"""

import json
import pathlib

import numpy as np
import scipy
from scipy.stats import theilslopes

rng = np.random.default_rng(20221211)
cases = []
for k in range(40):
    n = int(rng.integers(2, 14))
    t = np.sort(rng.uniform(-1.0, 1.0, n)).round(3)
    if k % 5 == 0 and n > 3:
        t[1] = t[0]  # a repeated time: that pair has no slope
    y = 3.0 + rng.normal(0.0, 2.0) * t + rng.normal(0.0, 0.1, n)
    outliers = rng.random(n) < 0.2
    y[outliers] += rng.normal(0.0, 5.0, outliers.sum())
    res = theilslopes(y, t, method="joint")
    cases.append(
        {
            "t": t.tolist(),
            "y": y.tolist(),
            "slope": float(res.slope),
            "intercept": float(res.intercept),
        }
    )

out = pathlib.Path(__file__).resolve().parents[2] / "host/tests/fixtures/theil_sen_scipy.json"
out.write_text(
    json.dumps({"generator": f"scipy {scipy.__version__} theilslopes(method='joint')", "cases": cases}, indent=1)
    + "\n"
)
print(f"wrote {out} ({len(cases)} cases)")
