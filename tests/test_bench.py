"""study bench: rows per (arm, method), ratios against rtb-lm measured in the same run."""

from __future__ import annotations

import numpy as np

import methods
from study.bench import REFERENCE, bench, format_table


def test_bench_rows_and_ratio():
    specs = ["newton-const:h=1"] + ([REFERENCE] if REFERENCE in methods.available() else [])
    df = bench(["panda"], targets=3, method_specs=specs, restarts=1, max_iter=30)
    assert list(df.method) == specs
    assert (df.targets == 3).all() and df.success_rate.between(0, 1).all()
    assert (df.median_ms > 0).all()
    if REFERENCE in specs:
        assert np.isclose(df.set_index("method").loc[REFERENCE, "ratio_to_rtb_lm"], 1.0)
    else:
        assert df.ratio_to_rtb_lm.isna().all()
    text = format_table(df)
    assert "newton-const:h=1" in text and "median ms" in text
