"""The results table of a sweep: records to a typed DataFrame, and a 2-axis grid as an envelope."""

from __future__ import annotations

import numpy as np

from .spec import SweepSpec, column_types


def frame(spec: SweepSpec, records: list[dict]):
    """The records as a DataFrame sorted by row, indexed by row, one typed column per spec column
    (int64, float64 with NaN for a missing value, nullable boolean, object). Each column is built as
    an array of its type at once: ~20x less pandas work than converting column by column."""
    import pandas as pd

    cols = spec.columns
    records = sorted(records, key=lambda r: r["row"])
    types = column_types(spec)
    data = {}
    for c in cols:
        values = [r.get(c) for r in records]
        t = types[c]
        if t == "int":
            data[c] = np.array(values, dtype="int64")
        elif t == "float":
            data[c] = np.array(values, dtype="float64")  # None -> NaN
        elif t == "bool":
            data[c] = pd.array(values, dtype="boolean")
        else:
            data[c] = pd.Series(values, dtype=object)  # kept object (pandas would infer str from an array)
    df = pd.DataFrame(data, columns=cols)
    df.index = pd.RangeIndex(0) if not records else pd.Index(data["row"], dtype="int64")
    return df



def envelope_grid(df, x_field: str, y_field: str, column: str):
    """A 2-axis grid sweep as (xs, ys, Z) with Z[j, i] = column at (xs[i], ys[j]); NaN where missing/error."""
    xs = sorted(df[x_field].dropna().unique())
    ys = sorted(df[y_field].dropna().unique())
    ix = {v: i for i, v in enumerate(xs)}
    iy = {v: j for j, v in enumerate(ys)}
    Z = np.full((len(ys), len(xs)), np.nan)
    ok = df["status"] == "ok"
    for x, y, z in zip(df.loc[ok, x_field], df.loc[ok, y_field], df.loc[ok, column]):
        Z[iy[y], ix[x]] = z
    return np.asarray(xs, float), np.asarray(ys, float), Z

