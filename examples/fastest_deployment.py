"""Fig. 1's fastest safe deployment: the shortest deployment.duration_s at 1 and 2 deg/s for which the
peak root moment stays within 135 N m and the linear model stays valid, for the paper and the smooth
profile, with the chain (L = 5 m) and the continuous beam.

    .venv/bin/python examples/fastest_deployment.py [--write-docs]

Each answer is ``wispsim.limit`` over 50..1500 s (a 21-value scan, 72.5 s apart, then bisection to
0.5 % of the range, 7.25 s). ``--write-docs`` puts the table into docs/sweeps.md ("Limits").
"""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path

import wispsim
from wispsim.sweep import build_scenario

REQUIRE = ["peak_root_moment_Nm<=135", "linear_valid"]
BETWEEN = (50.0, 1500.0)
DOC = Path(__file__).resolve().parents[1] / "docs" / "sweeps.md"
BEGIN, END = "<!-- fastest_deployment:begin -->", "<!-- fastest_deployment:end -->"


def rows():
    base = wispsim.preset("fig1").to_dict()
    for model in ("linear", "continuum"):
        for profile in ("paper", "smooth"):
            for rate in (1.0, 2.0):
                sc = build_scenario(base, {"model": model, "deployment.profile": profile, "spin.rate_deg_s": rate})
                t = time.process_time()
                res = wispsim.limit(sc, "deployment.duration_s", BETWEEN, REQUIRE)
                yield model, profile, rate, res, time.process_time() - t


def table() -> str:
    out = ["| model | profile | spin deg/s | status | shortest safe duration s | first unsafe s | peak M at the limit N m "
           "| fails beyond by | runs | CPU s |", "|---|---|---|---|---|---|---|---|---|---|"]
    for model, profile, rate, res, wall in rows():
        name = "chain L = 5 m" if model == "linear" else "continuous beam"
        if res.status == "limit":
            m = f"{res.summary['peak_root_moment_Nm']:.1f}"
            cells = [f"{res.limit:.1f}", f"{res.first_unsafe:.1f}", m, "; ".join(res.failed)]
        else:
            cells = ["-", "-", "-", res.message]
        out.append(f"| {name} | {profile} | {rate:g} | {res.status} | " + " | ".join(cells)
                   + f" | {res.runs} | {wall:.1f} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write-docs", action="store_true", help="replace the table in docs/sweeps.md")
    args = ap.parse_args()
    text = table()
    print(text)
    if args.write_docs:
        doc = DOC.read_text(encoding="utf-8")
        block = f"{BEGIN}\n{text}\n{END}"
        new, n = re.subn(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _: block, doc, flags=re.S)
        if n != 1:
            raise SystemExit(f"{DOC}: no {BEGIN} ... {END} block to replace")
        DOC.write_text(new, encoding="utf-8")
        print(f"-> {DOC}")


if __name__ == "__main__":
    main()
