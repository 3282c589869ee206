"""Step propagators interpolated along smooth pieces (wispsim/propagators.py) against the same
propagators exponentiated step by step."""

import numpy as np

from wispsim.integrate import exponentials
from wispsim.propagators import MIN_PIECE_STEPS, SmoothPropagators


def _oscillator(frequency, force):
    """Magnus-type exponents of x'' = -w(t)^2 x + f(t) over steps of 1 s (midpoint values), with
    a record of the steps asked for."""
    asked = []

    def exponents(idx):
        asked.extend(np.asarray(idx).tolist())
        t = np.asarray(idx, float) + 0.5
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
    E = _propagators(exponents, n)(0, n)
    assert np.abs(E - exact).max() < 1e-11 * np.abs(exact).max()
    assert len(set(asked)) < 0.2 * n  # the nodes and checks of a few pieces, not every step


def test_a_kink_inside_a_piece_is_caught_by_the_checks():
    # the frequency's slope jumps at t = 300, and nothing says so: the checks must find it
    n = 600
    exponents, _ = _oscillator(lambda t: 1.5 + 0.002 * np.abs(t - 300.2), lambda t: 0.1 + 0 * t)
    exact = exponentials(exponents(np.arange(n)))
    E = _propagators(exponents, n)(0, n)
    assert np.abs(E - exact).max() < 1e-11 * np.abs(exact).max()


def test_windows_get_the_same_propagators_as_one_call():
    # the layout is the whole run's: windows differ only by the products' round-off
    n = 700
    exponents, _ = _oscillator(lambda t: 1.0 + 0.5 * np.cos(t / 200), lambda t: 0.2 + 0 * t)
    props = _propagators(exponents, n)
    whole = props(0, n)
    cuts = [0, 37, 250, 251, 480, n]
    windows = np.concatenate([props(a, b) for a, b in zip(cuts[:-1], cuts[1:])])
    assert np.abs(windows - whole).max() <= 1e-15 * np.abs(whole).max()


def test_short_runs_are_exponentiated_step_by_step():
    n = MIN_PIECE_STEPS - 1
    exponents, _ = _oscillator(lambda t: 1.0 + 0 * t, lambda t: 0 * t)
    assert np.array_equal(_propagators(exponents, n)(0, n), exponentials(exponents(np.arange(n))))
