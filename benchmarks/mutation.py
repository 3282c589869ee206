"""Mutation score of the physics modules with mutmut (config: setup.cfg [mutmut]).

Copies the committed tree (``git archive HEAD``) to a scratch folder for the modules asked for (so that mutmut's ``mutants/`` never lands in the repository and other uncommitted work
does not leak in), runs ``nice mutmut run`` there, and writes the counts per module, the run times
and the surviving mutants (with their diffs) between the markers of the "Mutation score" section of
docs/testing.md.  A module or test file named in setup.cfg that does not exist (yet) is left out.

    python benchmarks/mutation.py                            # every module in setup.cfg, one run
    python benchmarks/mutation.py wispsim/equations.py ...   # these modules, one run (one folder)
    python benchmarks/mutation.py --resume wispsim/motion.py # go on with that folder's unchecked mutants
    python benchmarks/mutation.py --tests tests/test_x.py -k "not long" wispsim/x.py
                                                             # this run's selection instead of setup.cfg's
    python benchmarks/mutation.py --resume --mutants 'wispsim.models.nonlinear.x*core__*' wispsim/models/nonlinear.py
                                                             # only these mutants (fnmatch patterns)
    python benchmarks/mutation.py --report                   # only rewrite the docs from all folders
"""

from __future__ import annotations

import argparse
import configparser
import json
import os
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "testing.md"
SELECTION = "mutation-selection.txt"
BEGIN, END = "<!-- mutation-results:begin -->", "<!-- mutation-results:end -->"
STATUS = {1: "killed", 3: "killed", 0: "survived", 5: "no tests", 33: "no tests", 34: "skipped",
          36: "timeout", -24: "timeout", 24: "timeout", 152: "timeout", 255: "timeout", None: "not checked",
          -11: "segfault", -9: "segfault", 35: "suspicious"}


def _lines(cfg, key):
    return [v for v in cfg.get("mutmut", key, fallback="").splitlines() if v.strip()]


def prepare(work: Path, modules: list[str], deselect: list[str], tests: list[str], keyword: str | None) -> None:
    """Fresh copy of the committed tree with a setup.cfg reduced to the modules and to the test
    files that exist; ``tests`` and ``keyword`` replace the selection's test files and -k expression."""
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    archive = subprocess.run(["git", "archive", "HEAD"], cwd=ROOT, check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(work)], input=archive, check=True)
    cfg = configparser.ConfigParser()
    cfg.read(work / "setup.cfg")
    selection = _lines(cfg, "pytest_add_cli_args_test_selection")
    if tests:
        selection = tests + [a for a in selection if not a.startswith("tests/")]
    if keyword is not None:
        at = selection.index("-k")
        selection[at + 1] = keyword
    selection = [a for a in selection if not a.startswith("tests/") or (work / a.split("::")[0]).exists()]
    for node in deselect:
        selection += ["--deselect", node]
    cfg.set("mutmut", "only_mutate", "\n" + "\n".join(modules))
    cfg.set("mutmut", "pytest_add_cli_args_test_selection", "\n" + "\n".join(selection))
    with open(work / "setup.cfg", "w") as fh:
        cfg.write(fh)
    (work / SELECTION).write_text(" ".join(f'"{a}"' if " " in a else a for a in selection) + "\n")


def modules_in_config() -> list[str]:
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    return [m for m in _lines(cfg, "only_mutate") if (ROOT / m).is_file()]


def folder(root: Path, modules: list[str]) -> Path:
    return root / "+".join(m.replace("wispsim/", "").replace("/", "_").removesuffix(".py") for m in modules)


def run(work: Path, children: int, names: list[str]) -> float:
    mutmut = Path(sys.executable).with_name("mutmut")
    # bytecode written: the mutated module (all its mutants in one file, 4 MB for models/nonlinear.py)
    # is compiled once, not in each mutant's process (about a second per mutant)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(PYTHONPATH=str(work), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    start = time.perf_counter()
    subprocess.run(["nice", "-n", "19", str(mutmut), "run", "--max-children", str(children), *names], cwd=work,
                   env=env, check=False)
    seconds = time.perf_counter() - start
    spent = work / "mutation-seconds.txt"  # a resumed run adds its time
    before = float(spent.read_text()) if spent.exists() else 0.0
    spent.write_text(f"{before + seconds:.0f}\n")
    return seconds


def collect(work: Path) -> dict[str, dict]:
    """{module: {"counts": Counter(status), "survivors": [mutant names]}} from mutmut's .meta files."""
    out = {}
    for meta in sorted((work / "mutants").rglob("*.py.meta")):
        module = str(meta.relative_to(work / "mutants"))[: -len(".meta")]
        codes = json.loads(meta.read_text()).get("exit_code_by_key", {})
        statuses = {name: STATUS.get(code, "suspicious") for name, code in codes.items()}
        out[module] = {"counts": Counter(statuses.values()),
                       "survivors": sorted(n for n, s in statuses.items() if s in ("survived", "no tests"))}
    return out


_DIFFS = """
import json, sys
from mutmut.mutation.diff_apply import get_diff_for_mutant
out = {}
for name, path in json.loads(sys.stdin.read()):
    changed = [ln for ln in get_diff_for_mutant(name, path=path).splitlines()
               if ln[:1] in "+-" and not ln.startswith(("+++", "---"))]
    out[name] = " / ".join(ln.strip() for ln in changed)[:200]
print(json.dumps(out))
"""


def diffs_of(work: Path, names: dict[str, str]) -> dict[str, str]:
    """The changed lines of each mutant ({name: module path}), worked out in one process (``mutmut
    show`` costs a second each) and kept in the run's folder for the next report."""
    cache = work / "mutation-diffs.json"
    known = json.loads(cache.read_text()) if cache.exists() else {}
    todo = [(n, p) for n, p in names.items() if n not in known]
    if todo:
        out = subprocess.run([sys.executable, "-c", _DIFFS], cwd=work, input=json.dumps(todo), capture_output=True,
                             text=True, env=dict(os.environ, PYTHONPATH=str(work)), check=True).stdout
        known.update(json.loads(out))
        cache.write_text(json.dumps(known, indent=0))
    return known


def _earlier(modules_run: set[str], folders_run: set[str]) -> tuple[list[str], list[str], list[str]]:
    """The docs' table rows, selections and survivor lines of modules whose run folder is gone (a
    new machine, a cleared /tmp), kept as they were."""
    text = DOC.read_text()
    block = text[text.index(BEGIN) + len(BEGIN) : text.index(END)].splitlines()
    rows = [ln for ln in block if ln.startswith("| wispsim/") and ln.split("|")[1].strip() not in modules_run]
    selections = [ln for ln in block if ln.startswith("- ") and not ln.startswith("- `")
                  and ln[2:].split(":")[0] not in folders_run]

    def module(line):
        name = line[3:].split("`")[0]
        return name[: name.index(".x")].replace(".", "/") + ".py"

    survivors = [ln for ln in block if ln.startswith("- `wispsim.") and module(ln) not in modules_run]
    return rows, selections, survivors


def report(root: Path) -> str:
    res, seconds, selections = {}, {}, []
    for work in sorted(p for p in root.iterdir() if (p / "mutants").is_dir()):
        if (work / SELECTION).exists():
            selections.append(f"- {work.name.replace('+', ', ')}: `{(work / SELECTION).read_text().strip()}`")
        for module, r in collect(work).items():
            res[module] = (work, r)
            t = work / "mutation-seconds.txt"
            seconds[module] = float(t.read_text()) if t.exists() else None
    kept_rows, kept_selections, kept_survivors = _earlier(set(res), {w.name.replace("+", ", ") for w, _ in res.values()})
    rows = ["| module | mutants | killed | survived | no tests | timeout | suspicious | not checked / other | run time |",
            "|---|---|---|---|---|---|---|---|---|"]
    named = ("killed", "survived", "no tests", "timeout", "suspicious")
    total = Counter()
    for module, (_, r) in res.items():
        c = r["counts"]
        other = sum(c.values()) - sum(c[k] for k in named)
        took = f"{seconds[module] / 60:.0f} min" if seconds[module] else "unfinished"
        rows.append(f"| {module} | {sum(c.values())} | {c['killed']} | {c['survived']} | {c['no tests']} | "
                    f"{c['timeout']} | {c['suspicious']} | {other} | {took} |")
        total += c
    for row in kept_rows:
        rows.append(row)
        cells = [int(v) for v in row.split("|")[2:9]]
        total += Counter(dict(zip(named, cells[1:6]), other=cells[6]))
    other = sum(total.values()) - sum(total[k] for k in named)
    rows.append(f"| **all** | {sum(total.values())} | {total['killed']} | {total['survived']} | "
                f"{total['no tests']} | {total['timeout']} | {total['suspicious']} | {other} | |")
    selections += kept_selections
    lines = [f"Generated by `benchmarks/mutation.py` (mutmut {_mutmut_version()}, under `nice` on the shared "
             "2-core machine; the counts are those of the run, before the tests added for its survivors; the rows of "
             "runs whose scratch folder is gone are kept as they were).", "",
             *rows, "",
             *(["Test selection of each run (module group: pytest arguments):", "", *selections, ""] if selections else []),
             "Surviving mutants, and mutants that no selected test reaches:", ""]
    for module, (work, r) in res.items():
        diffs = diffs_of(work, {name: module for name in r["survivors"]})
        for name in r["survivors"]:
            lines.append(f"- `{name}`: `{diffs[name]}`")
    return "\n".join(lines + kept_survivors)


def _mutmut_version() -> str:
    from importlib.metadata import version

    return version("mutmut")


def write_doc(block: str) -> None:
    text = DOC.read_text()
    a, b = text.index(BEGIN) + len(BEGIN), text.index(END)
    DOC.write_text(text[:a] + "\n" + block + "\n" + text[b:])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help="modules to mutate (default: only_mutate in setup.cfg)")
    ap.add_argument("--workdir", default="/tmp/wispsim-mutation", type=Path)
    ap.add_argument("--max-children", type=int, default=1, help="parallel mutant runs (default 1: a shared machine)")
    ap.add_argument("--deselect", action="append", default=[], help="a test node id to leave out (repeatable)")
    ap.add_argument("--tests", action="append", default=[],
                    help="a test file or node id for this run, instead of setup.cfg's test files (repeatable)")
    ap.add_argument("-k", dest="keyword", help="this run's -k expression instead of setup.cfg's")
    ap.add_argument("--resume", action="store_true", help="keep the modules' scratch folders and their results")
    ap.add_argument("--mutants", action="append", default=[],
                    help="only these mutants (a name or an fnmatch pattern, e.g. 'wispsim.models.nonlinear.x*core__*'; repeatable)")
    ap.add_argument("--report", action="store_true", help="only rewrite docs/testing.md from the scratch folders")
    args = ap.parse_args(argv)
    if not args.report:
        modules = args.modules or modules_in_config()
        work = folder(args.workdir, modules)
        if not args.resume:
            prepare(work, modules, args.deselect, args.tests, args.keyword)
        print(f"mutating {', '.join(modules)} in {work}", flush=True)
        run(work, args.max_children, args.mutants)
    block = report(args.workdir)
    write_doc(block)
    print(block)


if __name__ == "__main__":
    main()
