"""``wispsim sweep`` and ``wispsim limit``: sweeps and limits from the command line."""

from __future__ import annotations

import sys

from .run import sweep
from .spec import load_spec


def run_sweep_cli(args) -> int:
    """``wispsim sweep SPEC.json --out results.parquet|csv [--scheduler ADDR] [--workers N] [--resume]``.

    Exit status 0 when every row is finished (rows with status error included), 1 if some could not be
    run (task failures: rerun with --resume). Spec and option errors raise (the CLI prints one line, exit 2).
    """
    from tqdm import tqdm

    spec = load_spec(args.spec)
    if args.scheduler and args.workers is not None:
        raise ValueError("--scheduler and --workers: give one (an existing cluster, or a LocalCluster of N workers)")
    bar = None

    def progress(done, total):  # the bar appears once the output is open (errors before it print alone)
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, initial=done, unit="scenario", file=sys.stderr, desc="sweep",
                       dynamic_ncols=True, mininterval=0.2)
        bar.n = done
        bar.refresh()

    try:
        df = sweep(spec, scheduler=args.scheduler, workers=args.workers, out=args.out, resume=args.resume,
                   progress=progress)
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
            bar = None
        print(f"wispsim: interrupted; the finished rows are in {args.out}: rerun with --resume to continue",
              file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.close()
    a = df.attrs
    ok = int((df["status"] == "ok").sum())
    errors = len(df) - ok - a["rows_not_run"]
    line = (f"sweep {spec.hash}: {a['rows_total']} rows: {ok} ok, {errors} error"
            + ("" if errors == 1 else "s") + f" ({a['rows_resumed']} from the existing file, {a['rows_run']} run)")
    if ok:
        worst = df.loc[df["root_moment_ratio"].idxmax()]
        line += f"; max M/allowable {worst['root_moment_ratio']:.4g} at row {int(worst['row'])}"
    print(line + f" -> {args.out}")
    if a["rows_not_run"]:
        print(f"wispsim: {a['rows_not_run']} rows could not be run; rerun with --resume", file=sys.stderr)
        return 1
    return 0



def run_limit_cli(scenario, args) -> int:
    """``wispsim limit NAME_OR_FILE --field F --between A B --require R [...] [--json OUT]``.

    Exit status 0 for every answer (limit, all_safe, none_safe); bad requirements, fields or ranges
    raise ScenarioError (the CLI prints one line per error, exit 2).
    """
    import json
    from pathlib import Path

    from ..limit import limit

    if args.scheduler and args.workers:
        raise ValueError("--scheduler and --workers: give one (an existing cluster, or a LocalCluster of N workers)")
    res = limit(scenario, args.field, tuple(args.between), args.require, scan=args.scan, safe_end=args.safe_end,
                workers=args.workers, scheduler=args.scheduler)
    head = (f"{scenario.data['name']}: {res.field} over {res.between[0]:g}..{res.between[1]:g} with "
            f"{', '.join(res.requirements)}")
    print(head + f" (safe end: {res.safe_end}): {res.status}: {res.message}")
    if res.status == "limit":
        s = res.summary
        print(f"  first unsafe {res.first_unsafe:.6g}: {'; '.join(res.failed)}")
        print(f"  at the limit {res.limit:.6g}: peak M {s['peak_root_moment_Nm']:.4g} N m "
              f"({100 * s['root_moment_ratio']:.1f} % of allowable), peak tip deflection "
              f"{s['peak_tip_deflection_m']:.4g} m, link rotation {s['peak_link_rotation_rad']:.3g} rad"
              f"{'' if s['linear_valid'] else ' (beyond linear validity)'}")
    elif res.worst is not None:
        w = res.worst
        print(f"  worst value seen: {w['value']:.6g} ({w['requirement']}"
              + (f", margin {100 * w['margin']:.1f} %" if w["margin"] is not None else "") + ")")
        if res.status == "none_safe" and res.failed:
            print(f"  at the safe end: {'; '.join(res.failed)}")
    print(f"  scan: {res.scan['points']} values {res.scan['spacing']:.4g} apart, then bisection to "
          f"{100 * res.tolerance:g} % of the range; {res.runs} runs")
    if args.json:
        Path(args.json).write_text(json.dumps(res.to_dict(), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    return 0
