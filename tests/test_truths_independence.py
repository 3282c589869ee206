"""Every truth module in tests/truths/ imports nothing from wispsim (tests/truths/__init__.py).

The scan reads each module's syntax tree: ``import wispsim...``, ``from wispsim... import``, and
``importlib.import_module("wispsim...")`` / ``__import__("wispsim...")`` with a literal name.  The
scanner itself is checked on sources that do import wispsim, so the check can fail.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

TRUTHS = Path(__file__).resolve().parent / "truths"


def wispsim_imports(source: str) -> list[str]:
    """The wispsim imports in a module's source, as 'line: statement'."""
    found = []

    def hit(name: str | None) -> bool:
        return bool(name) and (name == "wispsim" or name.startswith("wispsim."))

    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [f"{node.lineno}: import {a.name}" for a in node.names if hit(a.name)]
        elif isinstance(node, ast.ImportFrom):
            if hit(node.module) or any(hit(a.name) for a in node.names):
                found.append(f"{node.lineno}: from {node.module} import ...")
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
            if name in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant) \
                    and isinstance(node.args[0].value, str) and hit(node.args[0].value):
                found.append(f"{node.lineno}: {name}({node.args[0].value!r})")
    return found


MODULES = sorted(TRUTHS.glob("*.py"))


def test_the_truths_package_has_its_modules():
    names = {p.name for p in MODULES}
    assert {"__init__.py", "exact_chain.py", "continuum.py"} <= names


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_truth_module_imports_nothing_from_wispsim(path):
    assert wispsim_imports(path.read_text()) == [], f"{path.name} imports wispsim"


@pytest.mark.parametrize("source", [
    "import wispsim",
    "import numpy, wispsim.motion as m",
    "from wispsim import simulate",
    "from wispsim.deployment import plan",
    "def f():\n    from wispsim.modal import tables\n",
    "import importlib\nm = importlib.import_module('wispsim.equations')",
    "m = __import__('wispsim')",
])
def test_scanner_finds_a_wispsim_import(source):
    assert len(wispsim_imports(source)) == 1


@pytest.mark.parametrize("source", ["import numpy as np", "from scipy.linalg import eigh", "import wispsimulator",
                                    "x = 'wispsim'"])
def test_scanner_ignores_other_imports(source):
    assert wispsim_imports(source) == []
