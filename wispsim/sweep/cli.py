"""``wispsim sweep``: run a sweep spec from the command line with a progress bar."""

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

