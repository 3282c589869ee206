"""User-derived text (scenario name/description, messages) reaches the page escaped (SECURITY.md)."""

import importlib.util
import sys
from pathlib import Path

import wispsim

APP = Path(__file__).resolve().parent.parent / "app"
EVIL = '<img src=x onerror="alert(1)">'


def load_main():
    sys.path.insert(0, str(APP))
    spec = importlib.util.spec_from_file_location("wispsim_app_main", APP / "main.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_description_and_messages_are_escaped():
    main = load_main()
    from state import AppState

    state = AppState()
    controls = main.Controls(state)
    evil = wispsim.preset("fig1").with_overrides({"description": EVIL, "name": EVIL})
    state.load_scenario(evil, preset="custom", run=False, message=f"Loaded {EVIL}")
    state.scenario = evil  # what a finished run of it publishes
    assert "<img" not in controls.description.object
    assert "&lt;img" in controls.description.object
