"""Mutation score of the physics modules with mutmut (config: setup.cfg [mutmut]).

Copies the working tree to a scratch folder (so that mutmut's ``mutants/`` never lands in the
repository), runs ``nice mutmut run`` there on the modules asked for, and writes the counts per
module, the run time and the surviving mutants (with their diffs) between the markers of the
"Mutation score" section of docs/testing.md.  A module or test file named in setup.cfg that does
not exist (yet) is left out of the run.

    python benchmarks/mutation.py                            # every module in setup.cfg
    python benchmarks/mutation.py wispsim/equations.py       # just these
    python benchmarks/mutation.py --resume                   # re-use the scratch folder's results
    python benchmarks/mutation.py --report                   # only rewrite the docs from it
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
BEGIN, END = "<!-- mutation-results:begin -->", "<!-- mutation-results:end -->"
STATUS = {1: "killed", 3: "killed", 0: "survived", 5: "no tests", 33: "no tests", 34: "skipped",
          36: "timeout", -24: "timeout", 24: "timeout", 152: "timeout", 255: "timeout", None: "not checked",
          -11: "segfault", -9: "segfault"}


def _lines(cfg, key):
    return [v for v in cfg.get("mutmut", key, fallback="").splitlines() if v.strip()]


def prepare(work: Path, modules: list[str]) -> list[str]:
    """Fresh copy of the tree (tracked and untracked, not ignored files) with a setup.cfg reduced
    to the modules and test files that exist."""
    if work.exists():
        shutil.rmtree(work)
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, check=True,
                           capture_output=True, text=True).stdout.splitlines()
    for f in files:
        src = ROOT / f
        if src.is_file():
            dst = work / f
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    wanted = modules or _lines(cfg, "only_mutate")
    present = [m for m in wanted if (ROOT / m).is_file()]
    selection = [a for a in _lines(cfg, "pytest_add_cli_args_test_selection")
                 if not a.startswith("tests/") or (ROOT / a).exists()]
    cfg.set("mutmut", "only_mutate", "\n" + "\n".join(present))
    cfg.set("mutmut", "pytest_add_cli_args_test_selection", "\n" + "\n".join(selection))
    with open(work / "setup.cfg", "w") as fh:
        cfg.write(fh)
    return present


def run(work: Path, children: int) -> float:
    mutmut = Path(sys.executable).with_name("mutmut")
    env = dict(os.environ, PYTHONPATH=str(work), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    start = time.perf_counter()
    subprocess.run(["nice", "-n", "10", str(mutmut), "run", "--max-children", str(children)], cwd=work, env=env,
                   check=False)
    return time.perf_counter() - start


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


def diff_of(work: Path, name: str) -> str:
    mutmut = Path(sys.executable).with_name("mutmut")
    text = subprocess.run([str(mutmut), "show", name], cwd=work, capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(work))).stdout
    changed = [ln for ln in text.splitlines() if ln[:1] in "+-" and not ln.startswith(("+++", "---"))]
    return " / ".join(ln.strip() for ln in changed)[:200]


def report(work: Path, seconds: float | None) -> str:
    res = collect(work)
    rows = ["| module | mutants | killed | survived | no tests | timeout | other |", "|---|---|---|---|---|---|---|"]
    total = Counter()
    for module, r in res.items():
        c = r["counts"]
        other = sum(c.values()) - c["killed"] - c["survived"] - c["no tests"] - c["timeout"]
        rows.append(f"| {module} | {sum(c.values())} | {c['killed']} | {c['survived']} | {c['no tests']} | "
                    f"{c['timeout']} | {other} |")
        total += c
    other = sum(total.values()) - total["killed"] - total["survived"] - total["no tests"] - total["timeout"]
    rows.append(f"| **all** | {sum(total.values())} | {total['killed']} | {total['survived']} | "
                f"{total['no tests']} | {total['timeout']} | {other} |")
    lines = ["Generated by `benchmarks/mutation.py` (mutmut " + _mutmut_version() + ")" +
             (f"; this run took {seconds / 60:.0f} min on the shared 2-core machine." if seconds else "."), "",
             *rows, "", "Surviving mutants (and mutants no selected test reaches):", ""]
    for module, r in res.items():
        for name in r["survivors"]:
            lines.append(f"- `{name}`: `{diff_of(work, name)}`")
    return "\n".join(lines)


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
    ap.add_argument("--resume", action="store_true", help="keep the scratch folder and its results")
    ap.add_argument("--report", action="store_true", help="only rewrite docs/testing.md from the scratch folder")
    args = ap.parse_args(argv)
    seconds = None
    if not args.report:
        if not args.resume:
            print("mutating:", ", ".join(prepare(args.workdir, args.modules)))
        seconds = run(args.workdir, args.max_children)
    block = report(args.workdir, seconds)
    write_doc(block)
    print(block)


if __name__ == "__main__":
    main()
