"""khepera_common.tables: the one Markdown table and 'mean ± variance' helper every report
uses (a broken layout would break every results table)."""

import math

from khepera_common.tables import md_table, mean_var


def test_md_table_layout():
    assert md_table(["a", "b"], [(1, 2.5), ("x", None)]) == "| a | b |\n|---|---|\n| 1 | 2.5 |\n| x | None |\n"
    assert md_table(["only"], []) == "| only |\n|---|\n"


def test_mean_var_ignores_nan_and_says_when_there_is_nothing():
    assert mean_var([1.0, 2.0, 3.0]) == "2.00e+00 ± 6.7e-01"
    assert mean_var([1.0, math.nan, 3.0]) == "2.00e+00 ± 1.0e+00"  # NaN left out, not counted
    assert mean_var([math.nan, math.nan]) == "–" and mean_var([]) == "–"
