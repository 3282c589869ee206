"""Step propagators interpolated along smooth pieces (wispsim/propagators.py) against the same
propagators exponentiated step by step."""

import numpy as np
import pytest

from wispsim.integrate import exponentials
from wispsim.propagators import MIN_PIECE_STEPS, SmoothPropagators


def _oscillator(frequency, force):
    """Magnus-type exponents of x'' = -w(t)^2 x + f(t) over steps of 1 s (midpoint values) at
    (fractional) step positions, with a record of the positions asked for."""
    asked = []

    def exponents(position, member=None):
        asked.extend(np.asarray(position).tolist())
        t = np.asarray(position, float) + 0.5
        X = np.zeros((len(t), 3, 3))
        X[:, 0, 1] = 1.0
        X[:, 1, 0] = -frequency(t) ** 2
        X[:, 1, 2] = force(t)
        return X

    return exponents, asked


def _propagators(exponents, n, timescale=1e4):
    t0 = np.arange(n, dtype=float)
    return SmoothPropagators(exponents, t0, np.ones(n), np.zeros(n, bool), np.full(n, timescale))


def test_smooth_coefficients_are_interpolated_to_round_off_from_a_few_steps():
    n = 600
    exponents, asked = _oscillator(lambda t: 2.0 / (1 + t / 800) ** 2, lambda t: 0.3 * np.sin(t / 150))
    exact = exponentials(exponents(np.arange(n)))
    asked.clear()
    E = _propagators(exponents, n)(0, n)[:, 0]
    assert np.abs(E - exact).max() < 1e-11 * np.abs(exact).max()
    assert len(set(asked)) < 0.2 * n  # the nodes and checks of a few pieces, not every step


def test_a_kink_inside_a_piece_is_caught_by_the_checks():
    # the frequency's slope jumps at t = 300, and nothing says so: the checks must find it
    n = 600
    exponents, _ = _oscillator(lambda t: 1.5 + 0.002 * np.abs(t - 300.2), lambda t: 0.1 + 0 * t)
    exact = exponentials(exponents(np.arange(n)))
    E = _propagators(exponents, n)(0, n)[:, 0]
    assert np.abs(E - exact).max() < 1e-11 * np.abs(exact).max()


def test_windows_get_the_same_propagators_as_one_call():
    # the layout is the whole run's: windows differ only by the products' round-off
    n = 700
    exponents, _ = _oscillator(lambda t: 1.0 + 0.5 * np.cos(t / 200), lambda t: 0.2 + 0 * t)
    props = _propagators(exponents, n)
    whole = props(0, n)[:, 0]
    cuts = [0, 37, 250, 251, 480, n]
    windows = np.concatenate([props(a, b)[:, 0] for a, b in zip(cuts[:-1], cuts[1:])])
    assert np.abs(windows - whole).max() <= 1e-15 * np.abs(whole).max()


def test_short_runs_are_exponentiated_step_by_step():
    n = MIN_PIECE_STEPS - 1
    exponents, _ = _oscillator(lambda t: 1.0 + 0 * t, lambda t: 0 * t)
    assert np.array_equal(_propagators(exponents, n)(0, n)[:, 0], exponentials(exponents(np.arange(n))))


def test_chebyshev_polynomials_are_cos_k_arccos():
    from wispsim.propagators import PIECE_NODES, chebyshev

    u = np.linspace(-1.0, 1.0, 41)
    expected = np.cos(np.arange(PIECE_NODES) * np.arccos(u)[:, None])
    assert np.abs(chebyshev(u) - expected).max() < 1e-13


def test_pieces_start_where_the_steps_stop_being_one_smooth_function():
    from wispsim.propagators import MAX_PIECE_STEPS, PIECE_TIMESCALES, smooth_pieces

    h = np.ones(1000)
    h[300:340] = 0.5  # another step length from step 300 to 339
    t0 = np.concatenate([[0.0], np.cumsum(h)[:-1]])
    t0[600:] += 7.0  # a run of identical steps left out before step 600
    cut = np.zeros(1000, bool)
    cut[450] = True  # a breakpoint
    timescale = np.full(1000, 1e9)
    timescale[800:] = 10.0 / PIECE_TIMESCALES  # from step 800: a new piece every 10 s
    starts = smooth_pieces(t0, h, cut, timescale)
    # the step lengths, the breakpoint, the left-out run and the piece limit; then one piece per 10 s
    assert starts[starts < 800].tolist() == [0, MAX_PIECE_STEPS, 300, 340, 450, 600]
    late = starts[starts >= 800]
    assert 9 <= late[0] - 800 + 1 <= 11 and np.all(np.abs(np.diff(late) - 10) <= 1) and 1000 - late[-1] <= 11


@pytest.mark.parametrize("unit", [2.0**-20, 2.0**10])
def test_pieces_are_the_same_in_any_unit_of_time(unit):
    """The cuts compare step lengths and start times relative to the step length: a grid of
    microsecond or kilosecond steps is cut where the same grid in seconds is (a power of two: every
    scaled value is exact)."""
    from wispsim.propagators import PIECE_TIMESCALES, smooth_pieces

    h = np.ones(600)
    h[200:230] = 0.5
    t0 = np.concatenate([[0.0], np.cumsum(h)[:-1]])
    t0[400:] += 3.0
    cut = np.zeros(600, bool)
    timescale = np.full(600, 40.0 / PIECE_TIMESCALES)
    seconds = smooth_pieces(t0, h, cut, timescale)
    assert {200, 230, 400} <= set(seconds.tolist())
    assert np.array_equal(smooth_pieces(unit * t0, unit * h, cut, unit * timescale), seconds)


def test_a_smooth_piece_costs_its_nodes_and_two_checks():
    from wispsim.propagators import PIECE_NODES

    n = 100
    exponents, asked = _oscillator(lambda t: 1.0 + 0.001 * t, lambda t: 0.1 + 0 * t)
    props = _propagators(exponents, n)
    # Chebyshev-Lobatto points of the steps' start times 0 .. n - 1, and mid-way in the two widest
    # gaps (the middle one and one of its two equal neighbours)
    lobatto = (n - 1) * (1 - np.cos(np.pi * np.arange(PIECE_NODES) / (PIECE_NODES - 1))) / 2
    gaps = np.diff(lobatto)
    asked_sorted = np.sort(asked)
    near = lambda x: np.abs(asked_sorted - x).min() < 1e-12 * n  # noqa: E731
    assert len(asked) == PIECE_NODES + 2 and all(near(x) for x in lobatto)
    checks = [x for x in asked if not any(abs(x - y) < 1e-9 for y in lobatto)]
    gap_of = [int(np.searchsorted(lobatto, x)) - 1 for x in checks]
    assert all(abs(x - (lobatto[g] + gaps[g] / 2)) < 1e-12 * n for x, g in zip(checks, gap_of))
    assert sorted(gaps[gap_of]) == pytest.approx(sorted(gaps)[-2:], rel=1e-12)
    asked.clear()
    props(0, n)
    assert asked == []  # nothing more is exponentiated for the steps of the piece


def test_one_left_out_step_and_each_runs_own_timescale_bands_start_pieces():
    from wispsim.propagators import PIECE_TIMESCALES, smooth_pieces

    h = np.ones(120)
    t0 = np.arange(120, dtype=float)
    t0[70:] += 1.0  # exactly one identical step left out before step 70
    cut = np.zeros(120, bool)
    cut[45] = True
    timescale = np.full(120, 10.3 / PIECE_TIMESCALES)  # a new band every 10.3 s of each run
    starts = smooth_pieces(t0, h, cut, timescale).tolist()
    # runs 0-44, 45-69, 70-119; in each a piece starts at its start + ceil(m 10.3)
    assert starts == [0, 11, 21, 31, 42, 45, 56, 66, 70, 81, 91, 101, 112]


def test_a_small_forcing_with_a_kink_is_not_drowned_by_the_large_entries():
    # the forcing column (1e-9) carries the forced response: its kink must be seen beside O(1) entries
    n = 400
    exponents, _ = _oscillator(lambda t: 1.0 + 0 * t, lambda t: 1e-9 * (1 + 0.5 * np.abs(t - 200.3) / 200))
    exact = exponentials(exponents(np.arange(n)))
    E = _propagators(exponents, n)(0, n)[:, 0]
    forced = exact[:, :2, 2]  # the response to the forcing (the column's last entry is the constant 1)
    assert np.abs(E[:, :2, 2] - forced).max() < 1e-6 * np.abs(forced).max()


def test_a_window_has_one_propagator_per_step_and_a_piece_of_the_least_length_is_interpolated():
    from wispsim.propagators import PIECE_NODES

    n = MIN_PIECE_STEPS + 10
    exponents, asked = _oscillator(lambda t: 1.0 + 0.001 * t, lambda t: 0.1 + 0 * t)
    cut = np.zeros(n, bool)
    cut[MIN_PIECE_STEPS] = True  # a piece of the least length, then 10 steps exponentiated one by one
    props = SmoothPropagators(exponents, np.arange(n, dtype=float), np.ones(n), cut, np.full(n, 1e4))
    # the piece's nodes and checks, and the 10 steps after it, all asked for while building
    assert len(asked) == PIECE_NODES + 2 + 10 and sorted(asked)[-10:] == list(range(MIN_PIECE_STEPS, n))
    exact = exponentials(exponents(np.arange(n)))
    asked.clear()
    for lo, hi in ((3, MIN_PIECE_STEPS - 2), (MIN_PIECE_STEPS + 2, n), (0, n)):
        E = props(lo, hi)
        assert E.shape == (hi - lo, 1, 3, 3) and np.abs(E[:, 0] - exact[lo:hi]).max() < 1e-11
    assert asked == []


def test_an_empty_run_has_no_pieces():
    props = _propagators(_oscillator(lambda t: 1.0 + 0 * t, lambda t: 0 * t)[0], 0)
    assert len(props.direct) == 0 and len(props.starts) == 0 and props(0, 0).shape[0] == 0


@pytest.mark.parametrize("preset, model", [("fig1", "continuum"), ("fig4", "linear")])
def test_the_fast_paths_interpolate_most_steps(preset, model, monkeypatch):
    """Both linear models hand their pieces' nodes at the right (fractional) times: a node at the
    wrong time fails its piece's checks, and the halved pieces end up exponentiated step by step."""
    import wispsim
    import wispsim.propagators as propagators
    from wispsim.inputs import ScenarioInputs
    from wispsim.models import beam, chain

    counted = []
    monkeypatch.setattr(propagators, "exponentials", lambda X: counted.append(len(X)) or exponentials(X))
    sc = wispsim.preset(preset).with_overrides({"model": model})
    result = (beam if model == "continuum" else chain).simulate(ScenarioInputs(sc))
    # measured: 395 of 1991 steps (Fig. 1, beam), 141 of 600 (Fig. 4, chain)
    assert 0 < sum(counted) < 0.3 * (len(result.t) - 1)


@pytest.mark.parametrize("members, n, one_piece", [(2, 600, False), (3, 600, False), (2, 100, True)])
def test_runs_that_keep_every_piece_share_each_pieces_product(members, n, one_piece):
    """Runs of one step grid whose pieces all pass their checks (here the same oscillator) are
    evaluated piece by piece for all of them at once: the groups are a run's own pieces (one when
    the run is one piece), each with every run, and each run's propagators are those it gets alone."""
    exponents, _ = _oscillator(lambda t: 1.0 + 0.5 * np.cos(t / 200), lambda t: 0.2 + 0 * t)
    t0, h, cut, timescale = np.arange(n, dtype=float), np.ones(n), np.zeros(n, bool), np.full(n, 1e4)
    alone = SmoothPropagators(exponents, t0, h, cut, timescale)
    together = SmoothPropagators(exponents, t0, h, cut, timescale, members=members)
    pieces = sorted(zip(alone.starts.tolist(), alone.ends.tolist()))
    assert (len(pieces) == 1) == one_piece
    assert sorted(zip(together.starts.tolist(), together.ends.tolist())) == pieces
    m, first, last = together.piece_members
    assert np.all(last - first == members)
    assert all(sorted(m[i:j]) == list(range(members)) for i, j in zip(first, last))
    own = alone(0, n)[:, 0]
    E = together(0, n)
    assert E.shape == (n, members, 3, 3)
    for k in range(members):
        assert np.abs(E[:, k] - own).max() <= 1e-15 * np.abs(own).max()


def test_runs_that_halve_other_pieces_get_their_own_propagators_in_any_window():
    """A batch whose runs fail their checks at other places (a kink at another time in each, one run
    smooth) keeps other pieces per run: each run's propagators are still those it gets alone, and a
    window's are those of the whole call."""
    kinks = [None, 100.2, 30.2]

    def exponents(position, member):
        t = np.asarray(position, float) + 0.5
        kink = np.array([0.0 if k is None else 0.002 for k in kinks])[member]
        at = np.array([0.0 if k is None else k for k in kinks])[member]
        X = np.zeros((len(t), 3, 3))
        X[:, 0, 1] = 1.0
        X[:, 1, 0] = -(1.0 + 0.5 * np.cos(t / 200) + kink * np.abs(t - at)) ** 2
        X[:, 1, 2] = 0.2
        return X

    n = 600
    t0, h, cut, timescale = np.arange(n, dtype=float), np.ones(n), np.zeros(n, bool), np.full(n, 1e4)
    together = SmoothPropagators(exponents, t0, h, cut, timescale, members=len(kinks))
    m, first, last = together.piece_members
    assert np.any(last - first < len(kinks))  # some pieces are kept by some runs only
    whole = together(0, n)
    for k in range(len(kinks)):
        alone = SmoothPropagators(lambda p, _, k=k: exponents(p, np.full(len(p), k)), t0, h, cut, timescale)(0, n)[:, 0]
        assert np.abs(whole[:, k] - alone).max() <= 1e-15 * np.abs(alone).max()
    cuts = [0, 37, 250, 251, 480, n]
    windows = np.concatenate([together(a, b) for a, b in zip(cuts[:-1], cuts[1:])])
    assert np.abs(windows - whole).max() <= 1e-15 * np.abs(whole).max()
