"""Fig. 1's fastest safe deployment: the shortest deployment.duration_s at 1 and 2 deg/s for which the
peak root moment stays within 135 N m and the linear model stays valid, for the paper and the smooth
profile, with the chain (L = 5 m) and the continuous beam.

    .venv/bin/python examples/fastest_deployment.py [--write-docs]

Each answer is ``wispsim.limit`` over 50..1500 s (a 21-value scan, 72.5 s apart, then bisection to
0.5 % of the range, 7.25 s); then direct runs at 1 s steps around the chain's smooth-profile limit at
1 deg/s show how the sampled peak ripples near it. ``--write-docs`` puts both tables into
docs/sweeps.md ("Limits").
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


RIPPLE_BEGIN, RIPPLE_END = "<!-- fastest_deployment_ripple:begin -->", "<!-- fastest_deployment_ripple:end -->"


def ripple(around: float, profile: str = "smooth", rate: float = 1.0, half_width: int = 8) -> str:
    """Peak M by direct runs at 1 s steps of deployment.duration_s around a limit (the chain)."""
    base = build_scenario(wispsim.preset("fig1").to_dict(), {"deployment.profile": profile, "spin.rate_deg_s": rate})
    out = ["| deployment.duration_s | peak M N m (1 s outputs) | at t s | meets M <= 135 | peak M N m (0.1 s outputs) |",
           "|---|---|---|---|---|"]
    for d in range(int(around) - half_width, int(around) + half_width + 1):
        s = wispsim.simulate(build_scenario(base.to_dict(), {"deployment.duration_s": float(d)})).summary
        fine = wispsim.simulate(build_scenario(base.to_dict(), {"deployment.duration_s": float(d),
                                                                 "output.dt_s": 0.1})).summary
        out.append(f"| {d} | {s['peak_root_moment_Nm']:.2f} | {s['peak_root_moment_time_s']:g} | "
                   f"{'yes' if s['peak_root_moment_Nm'] <= 135 else 'no'} | {fine['peak_root_moment_Nm']:.2f} |")
    return "\n".join(out)


def replace_block(doc: str, begin: str, end: str, text: str) -> str:
    new, n = re.subn(re.escape(begin) + ".*?" + re.escape(end), lambda _: f"{begin}\n{text}\n{end}", doc, flags=re.S)
    if n != 1:
        raise SystemExit(f"{DOC}: no {begin} ... {end} block to replace")
    return new


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write-docs", action="store_true", help="replace the table in docs/sweeps.md")
    args = ap.parse_args()
    text = table()
    print(text)
    chain_smooth_1 = wispsim.limit(build_scenario(wispsim.preset("fig1").to_dict(),
                                                  {"deployment.profile": "smooth", "spin.rate_deg_s": 1.0}),
                                   "deployment.duration_s", BETWEEN, REQUIRE)
    near = ripple(chain_smooth_1.limit)
    print(near)
    if args.write_docs:
        doc = replace_block(DOC.read_text(encoding="utf-8"), BEGIN, END, text)
        DOC.write_text(replace_block(doc, RIPPLE_BEGIN, RIPPLE_END, near), encoding="utf-8")
        print(f"-> {DOC}")


if __name__ == "__main__":
    main()
