"""app/main.py without a browser: user-derived text (scenario name/description, messages) reaches the
page escaped (SECURITY.md); the validator's messages appear under the widget they name."""

import dataclasses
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
    controls.card("spin")
    assert controls.errors == {}  # made on a field's first error, not for every widget up front
    good = state.result
    state.final_length_m = 10.0  # an extrusion that ends shorter than it starts
    assert state.result is good
    assert "final_length_m" not in controls.errors  # its card is not made yet (the page is built in parts)
    controls.card("deployment")
    pane = controls.errors["final_length_m"]
    assert pane.visible and "final_length_m" in pane.object
    assert pane in controls.containers["final_length_m"].objects
    assert set(controls.errors) == {p for p in state.errors if p in controls.containers}
    state.final_length_m = 150.0
    assert not pane.visible and pane.object == ""


def test_the_collapsed_advanced_card_makes_its_widgets_when_first_opened():
    main = load_main()
    from state import AppState

    state = AppState()
    controls = main.Controls(state)
    card = controls.card("advanced")
    assert card.collapsed and card.objects == [] and "EI_Nm2" not in controls.widgets
    state.youngs_modulus_GPa = 150.0  # changed while closed: the widget made later shows it
    card.collapsed = False
    fields = main.CARDS["advanced"][1]
    assert card.objects == [controls.field(p) for p in fields]
    assert controls.widgets["youngs_modulus_GPa"].value == 150.0
    controls.widgets["tube_wall_m"].value = 0.003  # bound to the state like every other widget
    assert state.tube_wall_m == 0.003
    card.collapsed = True
    card.collapsed = False
    assert card.objects == [controls.field(p) for p in fields]  # made once


def test_a_card_built_in_turns_ends_with_every_field_in_order():
    main = load_main()
    import panel as pn
    from state import AppState

    controls = main.Controls(AppState())
    for key in ("deployment", "model"):
        parent = pn.Column()
        steps = controls.card_steps(key, parent)
        fields = main.CARDS[key][1]
        assert len(steps) == -(-len(fields) // main.FIELDS_PER_TURN) > 1
        steps[0]()
        (card,) = parent.objects
        assert len(card.objects) == main.FIELDS_PER_TURN and not card.collapsed
        for step in steps[1:]:
            step()
        assert parent.objects == [card]
        assert card.objects == [controls.damping_note if p == main.NOTE else controls.field(p) for p in fields]


def _text(html_text: str) -> str:
    import re
    return re.sub(r"<[^>]+>", "", html_text)


def test_round_off_is_shown_as_zero_relative_to_the_largest_deflection():
    load_main()
    import views
    from state import AppState

    state = AppState()
    state.run_sync()
    r = state.result  # Fig. 1: a spin about b₁ alone, the x-plane stays at rest (x₁ exactly 0)
    assert r.summary["peak_tip_x_m"] == 0.0
    text = _text(views.summary_html(r))
    assert "|x₁| 0 m" in text and f"|y₁| {r.summary['peak_tip_y_m']:.3g} m" in text
    noisy = dataclasses.replace(r, tip_x=1e-16 * r.tip_y)  # x₁ at round-off, as a reference run gives
    assert 0 < noisy.summary["peak_tip_x_m"] < 1e-12 * noisy.summary["peak_tip_y_m"]
    assert "|x₁| 0 m" in _text(views.summary_html(noisy))
    assert views.shown(2e-9, 1.0) == "2e-09" and views.shown(-1e-9, 1.0) == "0" and views.shown(0.0, 0.0) == "0"
    from beam3d import Beam3D
    caption = Beam3D(state).caption.object  # the 3D view's caption at the peak
    assert "tip x₁ = 0 m" in caption and "26 links" in caption
    state.model = "continuum"
    assert "sample points" in Beam3D(state).caption.object


def test_chain_cards_say_how_far_the_chain_is_from_the_continuous_beam():
    load_main()
    import views
    from state import AppState

    state = AppState()
    state.run_sync()
    chain = wispsim.simulate(wispsim.preset("fig1")).summary
    beam = wispsim.simulate(wispsim.preset("fig1").with_overrides({"model": "continuum"})).summary
    text = _text(views.summary_html(state.result))
    for key in ("peak_tip_deflection_m", "peak_root_moment_Nm"):
        pct = 100 * (chain[key] / beam[key] - 1)
        assert f"chain L = 5 m: +{pct:.0f} % over the continuous beam ({beam[key]:.4g}" in text
    state.model = "continuum"
    text = _text(views.summary_html(state.result))
    assert "over the continuous beam" not in text and "continuous beam / " in text
    assert "largest slope of the beam" in text


def test_the_link_length_is_disabled_for_the_beam_and_the_overlay_for_a_beam_run():
    main = load_main()
    from state import AppState

    state = AppState()
    controls = main.Controls(state)
    controls.card("model")
    assert not controls.widgets["link_length_m"].disabled
    state.model = "continuum"
    assert controls.widgets["link_length_m"].disabled and controls.inputs["link_length_m"].disabled
    assert "unused" in controls.widgets["link_length_m"].label
    state.load_scenario(wispsim.preset("fig4").with_overrides({"model": "nonlinear"}), run=False)
    assert state.model == "nonlinear" and "nonlinear" in controls.widgets["model"].options.values()
    state.load_preset("fig1", run=False)
    assert state.model == "linear" and not controls.widgets["link_length_m"].disabled


def test_the_report_is_one_html_file_of_the_shown_run():
    import html as html_mod
    import re

    load_main()
    from report import report_html
    from state import AppState

    state = AppState()
    assert report_html(state) == ""  # nothing shown yet
    state.run_sync()
    state.overlay_beam = True
    state.pin()
    text = report_html(state)
    pre = re.search(r'<pre class="ws-report-scenario">(.*?)</pre>', text, re.S).group(1)
    assert wispsim.Scenario.from_json(html_mod.unescape(pre).encode()) == wispsim.preset("fig1")
    ref = wispsim.simulate(wispsim.preset("fig1")).summary
    assert f'<span class="ws-peak-M">{ref["peak_root_moment_Nm"]:.4g}</span>' in text
    assert f"wispsim {wispsim.__version__}" in text
    assert text.count('"name":"Figure"') == 3  # the three plots in the embedded document
    assert "M beam" in text and "pin 1" in text  # the overlays on screen are in it
    assert not re.findall(r"""<(?:script|link|img|iframe)\b[^>]*(?:src|href)\s*=""", text)  # all inline


def test_a_slider_release_is_the_value_on_its_step_not_the_float_it_landed_on():
    """noUiSlider's steps of 0.01 from -3 land on 1.8699999999999992: the run, the URL and the box
    beside the slider (which showed "1.869999") take 1.87, the value the slider's label shows."""
    main = load_main()
    import param
    from state import AppState

    state = AppState()
    controls = main.Controls(state)
    controls.card("spin")
    controls.card("model")
    for pname, landed, want in (("omega1_deg_s", 1.8699999999999992, 1.87),
                                ("damping_ratio", 0.034999999999999996, 0.035)):
        assert landed != want
        slider = controls.widgets[pname]
        with param.edit_constant(slider):
            slider.value_throttled = landed
        assert getattr(state, pname) == want and controls.inputs[pname].value == want
    controls.inputs["omega1_deg_s"].value = 1.8699999999999992  # typed: exact values are kept
    assert state.omega1_deg_s == 1.8699999999999992


def test_a_pin_is_named_in_the_plots_legends_by_its_run():
    """The legends said "pin 1", "pin 2" only: which run each dashed line was went unsaid."""
    load_main()
    from state import AppState
    from views import TracePlots

    state = AppState()
    state.run_sync()
    plots = TracePlots(state)
    state.pin()
    state.omega1_deg_s = 2.0
    state.pin()
    labels = [p["label"] for p in state.pinned]
    assert labels[0] == "pin 1: fig1 (peak M 10.6 N·m)"
    assert labels[1] == "pin 2: fig1-modified (peak M 21.5 N·m)"
    for fig in plots.figs:
        shown = [item.label.value for item in fig.legend[0].items if item.visible]
        assert [text for text in shown if text.startswith("pin")] == labels
    state.clear_pins()
    state.pin()  # a pin slot used again takes the new run's name
    assert [item.label.value for item in plots.f_M.legend[0].items if item.visible][-1] == state.pinned[0]["label"]


def test_a_slider_widened_for_a_typed_value_narrows_again_when_the_value_comes_back():
    """A mistyped 3000 m (refused by the validator) widened the length slider to 1..3000 m for good,
    and a typed 40 deg/s left ω₁'s -3..3 deg/s in a sliver of a -3..40 slider."""
    main = load_main()
    from state import AppState

    state = AppState()
    controls = main.Controls(state)
    controls.card("spin")
    controls.card("deployment")
    slider = controls.widgets["initial_length_m"]
    assert (slider.start, slider.end) == (1.0, 300.0)
    controls.inputs["initial_length_m"].value = 3000.0
    assert "initial_length_m" in state.errors and (slider.start, slider.end, slider.value) == (1.0, 3000.0, 3000.0)
    controls.inputs["initial_length_m"].value = 15.0
    assert state.errors == {} and (slider.start, slider.end, slider.value) == (1.0, 300.0, 15.0)
    omega = controls.widgets["omega1_deg_s"]
    controls.inputs["omega1_deg_s"].value = 40.0
    controls.inputs["omega1_deg_s"].value = -5.0  # below the soft range this time
    assert (omega.start, omega.end, omega.value) == (-5.0, 3.0, -5.0)
    controls.inputs["omega1_deg_s"].value = 1.0
    assert (omega.start, omega.end, omega.value) == (-3.0, 3.0, 1.0)


def test_reset_to_preset_is_off_for_a_scenario_that_has_no_preset():
    main = load_main()
    from state import AppState

    state = AppState()
    controls = main.Controls(state)
    assert not controls.reset.disabled
    state.load_upload(wispsim.preset("fig2").with_overrides({"name": "mine"}).to_json().encode(), "mine.json")
    assert state.preset == "custom" and controls.reset.disabled  # pressing it did nothing
    state.preset = "fig1"
    assert not controls.reset.disabled


def test_a_cleared_number_box_shows_the_value_in_use_again():
    """Emptying ω₁'s box left it blank while the run on screen was for 1 deg/s; EI's blank means
    "from the tube" and stays blank."""
    main = load_main()
    from state import AppState

    state = AppState()
    controls = main.Controls(state)
    controls.card("spin")
    controls.inputs["omega1_deg_s"].value = None
    assert state.omega1_deg_s == 1.0 and controls.inputs["omega1_deg_s"].value == 1.0
    controls.card("advanced").collapsed = False
    controls.widgets["EI_Nm2"].value = 1000.0
    controls.widgets["EI_Nm2"].value = None
    assert state.EI_Nm2 is None and controls.widgets["EI_Nm2"].value is None
