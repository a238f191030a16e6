"""Markdown tables and the figures in them, one place for every report the commands write
(khepera_experiments' tables, lbd_training train's report)."""

from __future__ import annotations

import numpy as np


def md_table(header, rows) -> str:
    """A Markdown table: the header row, the rule, then each row's cells as str()."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def mean_var(values) -> str:
    """'mean ± variance' of the finite-or-NaN values (NaN ignored; all NaN: '–'), the layout
    of the thesis' Tables 4.3 and 4.4."""
    v = np.asarray(values, dtype=float)
    if v.size == 0 or np.isnan(v).all():
        return "–"
    return f"{np.nanmean(v):.2e} ± {np.nanvar(v):.1e}"
