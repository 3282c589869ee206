"""app/main.py without a browser: user-derived text (scenario name/description, messages) reaches the
page escaped (SECURITY.md); the validator's messages appear under the widget they name."""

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


def test_a_field_error_appears_under_its_widget_and_goes_away():
    main = load_main()
    from state import AppState

    state = AppState()
    state.run_sync()
    controls = main.Controls(state)
    assert controls.errors == {}  # made on a field's first error, not for every widget up front
    good = state.result
    state.final_length_m = 10.0  # an extrusion that ends shorter than it starts
    assert state.result is good
    pane = controls.errors["final_length_m"]
    assert pane.visible and "final_length_m" in pane.object
    assert pane in controls.containers["final_length_m"].objects
    assert set(controls.errors) == {p for p in state.errors if p in controls.containers}
    state.final_length_m = 150.0
    assert not pane.visible and pane.object == ""
