"""Command line: ``wispsim run | scenario | modes | figures | sweep | limit | library | add-user`` (also ``python -m wispsim``).

User errors (bad scenario, bad option) print one line naming the field and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .presets import PRESETS, preset
from .integrate import SimulationError
from .scenario import Scenario, ScenarioError, field_spec


class UsageError(Exception):
    pass


def load_scenario(name_or_file: str, sets: list[str] | None = None) -> Scenario:
    """A preset name or a JSON file, with ``--set key=value`` overrides (value parsed as JSON)."""
    if name_or_file in PRESETS:
        scenario = preset(name_or_file)
    else:
        path = Path(name_or_file)
        if not path.is_file():
            raise UsageError(f"{name_or_file!r} is neither a preset ({', '.join(PRESETS)}) nor a file")
        scenario = Scenario.from_json(path.read_bytes())
    overrides = {}
    for item in sets or []:
        if "=" not in item:
            raise UsageError(f"--set {item!r}: expected key=value, e.g. deployment.v_max_m_s=0.2")
        key, raw = item.split("=", 1)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        spec = field_spec(key.strip())
        if spec is not None and spec.kind in ("str", "choice") and not isinstance(value, str):
            value = raw  # a text field takes the text as typed: --set name=2024 is the name "2024"
        overrides[key.strip()] = value
    return scenario.with_overrides(overrides) if overrides else scenario


def _cmd_run(args) -> int:
    from .simulate import simulate

    scenario = load_scenario(args.scenario, args.set)
    result = simulate(scenario)
    to_stdout = args.out == "-"
    if to_stdout:
        sys.stdout.write(result.to_csv())
    else:
        result.to_csv(args.out)
    if args.summary:
        Path(args.summary).write_text(result.summary_json() + "\n")
    s = result.summary
    print(f"{scenario.data['name']}: peak |x1| {s['peak_tip_x_m']:.4g} m, peak |y1| {s['peak_tip_y_m']:.4g} m, "
          f"peak M {s['peak_root_moment_Nm']:.4g} N m ({100 * s['root_moment_ratio']:.1f} % of allowable), "
          f"{len(result.t)} rows -> {'standard output' if to_stdout else args.out} ({s['compute_time_s'] * 1e3:.0f} ms)",
          file=sys.stderr if to_stdout else sys.stdout)
    for flag in s["flags"]:
        print(f"warning: {flag}", file=sys.stderr)
    return 0


def _cmd_scenario(args) -> int:
    print(load_scenario(args.name, args.set).to_json())
    return 0


def _cmd_modes(args) -> int:
    from .simulate import spinning_frequencies

    scenario = load_scenario(args.scenario, args.set)
    f = spinning_frequencies(scenario, args.length)
    w = scenario.spin["omega_rad_s"]
    what = (f"continuous beam at outside length {args.length:g} m, {scenario.chain['modes']} modes"
            if scenario.data["model"] == "continuum" else
            f"chain at outside length {args.length:g} m: n = {f['n']} links of L = {scenario.chain['link_length_m']:g} m")
    print(f"{what}; spin at t = 0: [{w[0]:.6g}, {w[1]:.6g}, {w[2]:.6g}] rad/s" if scenario.spin["kind"] == "constant"
          else f"{what}; spin taken at t = 0")
    print(f"{'mode':>4}  {'non-rotating rad/s':>18}  {'Hz':>10}  {'with spin rad/s':>16}  {'Hz':>10}")
    for i, (a, b) in enumerate(zip(f["nonrotating"], f["spinning"]), 1):
        print(f"{i:>4}  {a:18.6g}  {a / (2 * np.pi):10.4g}  {b:16.6g}  {b / (2 * np.pi):10.4g}")
    return 0


def _cmd_figures(args) -> int:
    from .figures import write_figures

    for path in write_figures(Path(args.out)):
        print(path)
    return 0


def _cmd_sweep(args) -> int:
    from .sweep.cli import run_sweep_cli

    return run_sweep_cli(args)


def _cmd_limit(args) -> int:
    from .sweep.cli import run_limit_cli

    return run_limit_cli(load_scenario(args.scenario, args.set), args)


def _cmd_library(args) -> int:
    from .library import LibraryError, LibraryStore

    store = LibraryStore(args.library)
    try:
        if args.action == "export":
            text = json.dumps(store.export(), indent=1, ensure_ascii=False) + "\n"
            if args.out in (None, "-"):
                sys.stdout.write(text)
            else:
                Path(args.out).write_text(text, encoding="utf-8")
                print(f"{len(store.export()['entries'])} entries -> {args.out}", file=sys.stderr)
            return 0
        try:
            data = json.loads(Path(args.file).read_bytes())
        except json.JSONDecodeError as exc:
            raise UsageError(f"{args.file}: not valid JSON ({exc})") from None
        added, skipped = store.import_(data)
        print(f"{args.file}: {added} added, {skipped} already there -> {store.path}")
        return 0
    except LibraryError as exc:
        raise UsageError(str(exc)) from None


def _cmd_add_user(args) -> int:
    import getpass

    from .users import UsersFileError, add_user

    if sys.stdin.isatty():
        password = getpass.getpass(f"password for {args.name}: ")
        if getpass.getpass("again: ") != password:
            raise UsageError("the two passwords differ")
    else:
        password = sys.stdin.readline().rstrip("\r\n")
    try:
        new = add_user(args.users_file, args.name, password)
    except UsersFileError as exc:
        raise UsageError(str(exc)) from None
    print(f"{'added' if new else 'changed the password of'} {args.name} in {args.users_file}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wispsim", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate a preset or scenario JSON, write CSV")
    run.add_argument("scenario", help=f"preset ({', '.join(PRESETS)}) or scenario JSON file")
    run.add_argument("--out", required=True, help="CSV file ('-': standard output, the summary line then on "
                     "standard error): " + ",".join(__import__("wispsim.result").result.CSV_COLUMNS))
    run.add_argument("--summary", help="JSON file for the summary (peaks, times, ratio, flags)")
    run.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field by its JSON name, dotted")
    run.set_defaults(func=_cmd_run)
    sc = sub.add_parser("scenario", help="print a preset as JSON")
    sc.add_argument("name")
    sc.add_argument("--set", action="append", metavar="KEY=VALUE")
    sc.set_defaults(func=_cmd_scenario)
    md = sub.add_parser("modes", help="natural frequencies at an outside length, under the spin at t = 0")
    md.add_argument("scenario")
    md.add_argument("--length", type=float, required=True, help="outside length, m")
    md.add_argument("--set", action="append", metavar="KEY=VALUE")
    md.set_defaults(func=_cmd_modes)
    fg = sub.add_parser("figures", help="write the paper's figures as standalone HTML")
    fg.add_argument("--out", required=True, help="output directory")
    fg.set_defaults(func=_cmd_figures)
    sw = sub.add_parser("sweep", help="run a sweep spec (docs/sweeps.md)")
    sw.add_argument("spec")
    sw.add_argument("--out", required=True, help="results .parquet or .csv (written incrementally)")
    sw.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786")
    sw.add_argument("--workers", type=int, help="start a LocalCluster with N workers")
    sw.add_argument("--resume", action="store_true", help="skip scenarios already in --out")
    sw.set_defaults(func=_cmd_sweep)
    lib = sub.add_parser("library", help="export or import the team library as JSON (backup)")
    lib_sub = lib.add_subparsers(dest="action", required=True)
    ex = lib_sub.add_parser("export", help="write the whole library (trash included) as JSON")
    ex.add_argument("--out", help="JSON file (default: standard output)")
    im = lib_sub.add_parser("import", help="add the entries of an export; entries already there are skipped")
    im.add_argument("file", help="JSON file written by `wispsim library export`")
    for q in (ex, im):
        q.add_argument("--library", help="SQLite file (default: $WISPSIM_LIBRARY or ./wispsim-library.sqlite3)")
    lib.set_defaults(func=_cmd_library)
    au = sub.add_parser("add-user", help="add a sign-in user (or change the password); password read from stdin")
    au.add_argument("users_file", metavar="USERS_FILE", help="the file WISPSIM_USERS_FILE names (created if missing)")
    au.add_argument("name", metavar="NAME")
    au.set_defaults(func=_cmd_add_user)
    lm = sub.add_parser("limit", help="the limit of one field for requirements on the results (docs/sweeps.md)")
    lm.add_argument("scenario", help=f"preset ({', '.join(PRESETS)}) or scenario JSON file")
    lm.add_argument("--field", required=True, help="numeric scenario field (dotted) or spin.rate_deg_s, spin.tilt")
    lm.add_argument("--between", nargs=2, type=float, required=True, metavar=("A", "B"), help="the range searched")
    lm.add_argument("--require", action="append", required=True, metavar="REQ",
                    help="e.g. root_moment_ratio<=0.5, peak_tip_deflection_m<=2, linear_valid (repeat for several)")
    lm.add_argument("--scan", type=int, default=21, help="values run first over the range (default 21: 5 %% apart)")
    lm.add_argument("--safe-end", choices=("auto", "low", "high"), default="auto",
                    help="the end to search from (auto: the end that meets the requirements; low if both do)")
    lm.add_argument("--json", help="write the answer as JSON")
    lm.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786")
    lm.add_argument("--workers", type=int, default=0, help="start a LocalCluster with N workers (default 0: in-process)")
    lm.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a field of the scenario")
    lm.set_defaults(func=_cmd_limit)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ScenarioError as exc:
        for field, message in exc.errors:
            print(f"wispsim: error: {field}: {message}", file=sys.stderr)
        return 2
    except (UsageError, ValueError, OSError) as exc:
        print(f"wispsim: error: {exc}", file=sys.stderr)
        return 2
    except SimulationError as exc:
        print(f"wispsim: simulation failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
