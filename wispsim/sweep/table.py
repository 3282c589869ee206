"""The results table of a sweep: records to a typed DataFrame, and a 2-axis grid as an envelope."""

from __future__ import annotations

import numpy as np

from .spec import SweepSpec, column_types


def frame(spec: SweepSpec, records: list[dict]):
    import pandas as pd

    cols = spec.columns
    records = sorted(records, key=lambda r: r["row"])
    df = pd.DataFrame({c: [r.get(c) for r in records] for c in cols}, columns=cols)
    types = column_types(spec)
    for c in cols:
        t = types[c]
        if t == "int":
            df[c] = df[c].astype("int64")
        elif t == "float":
            df[c] = pd.to_numeric(df[c], errors="coerce").astype("float64")
        elif t == "bool":
            df[c] = df[c].astype("boolean")
        else:
            df[c] = df[c].astype(object)
    df.index = pd.RangeIndex(len(df)) if len(df) == 0 else pd.Index(df["row"].to_numpy(), dtype="int64")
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

