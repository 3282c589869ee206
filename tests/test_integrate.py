"""The fast path's kernels against scipy: the matrix exponential of Magnus exponents (balanced per
oscillator and sorted by scaling power inside), the propagation of the states against the plain product."""

import math
import re
import warnings

import numpy as np
import pytest
from scipy.linalg import expm

from wispsim.integrate import (STEPS_PER_LENGTH_TIMESCALE, DivergenceError, balancing, exponentials, expm_batch,
                              inf_norms, length_limited, output_windows, propagate, settled_runs, small_matmul,
                              small_matmul_t, step_nodes)


def _exponents(rng, count, modes):
    """Exponents shaped like a step of s = [q, q', 1]: h on the q-q' diagonal, -h Omega_k^2 below,
    couplings and a forcing column; modes of very different frequencies, steps of 0.01-4 rad."""
    n = 2 * modes + 1
    X = np.zeros((count, n, n))
    omega = np.geomspace(0.5, 60.0, modes)
    h = rng.uniform(0.001, 4.0 / omega.max(), count)[:, None]
    k = np.arange(modes)
    X[:, k, modes + k] = h
    X[:, modes + k, k] = -h * omega**2
    X[:, modes:2 * modes, :2 * modes] += 0.05 * h[:, :, None] * omega.max() * rng.normal(size=(count, modes, 2 * modes))
    X[:, modes:2 * modes, -1] = h * rng.normal(size=(count, modes))
    return X


def test_exponentials_of_balanced_exponents_are_scipys():
    """1100 exponents: three chunks of expm_batch's (512), the last one partial."""
    rng = np.random.default_rng(7)
    X = _exponents(rng, 1100, 4)
    expected = np.array([expm(x) for x in X])
    got = exponentials(X.copy())
    scale = np.abs(expected).max(axis=(1, 2), keepdims=True)
    assert np.abs(got - expected).max(axis=(1, 2)).max() < 1e-12 * scale.max()
    assert np.all(np.abs(got - expected) <= 1e-12 * scale)


def test_expm_batch_with_norms_from_zero_to_many_squarings():
    rng = np.random.default_rng(8)
    X = rng.normal(size=(200, 5, 5)) * np.geomspace(1e-6, 40.0, 200)[:, None, None] / 5
    expected = np.array([expm(x) for x in X])
    got = expm_batch(X)
    assert np.all(np.abs(got - expected) <= 1e-12 * np.abs(expected).max(axis=(1, 2), keepdims=True))


def test_inf_norms_are_the_largest_row_sums_and_a_single_exponential_is_scipys():
    """inf_norms against numpy's inf-norm of each matrix; expm_batch of a stack of one matrix (norm
    5.3: three squarings) against scipy, and of none."""
    rng = np.random.default_rng(4)
    X = rng.normal(size=(6, 5, 5))
    assert np.allclose(inf_norms(X), np.linalg.norm(X, np.inf, axis=(1, 2)), rtol=1e-15, atol=0)
    one = rng.normal(size=(1, 5, 5))
    want = expm(one[0])
    assert np.abs(expm_batch(one)[0] - want).max() < 1e-13 * np.abs(want).max()  # measured 2e-14
    assert expm_batch(np.zeros((0, 5, 5))).shape == (0, 5, 5)


def test_propagation_is_the_product_of_the_steps():
    rng = np.random.default_rng(9)
    E = np.eye(5) + 0.1 * rng.normal(size=(101, 5, 5))  # not a multiple of the block length
    s0 = rng.normal(size=5)
    states = [s0]
    for Ei in E:
        states.append(Ei @ states[-1])
    expected = np.array(states)
    assert np.allclose(propagate(E, s0), expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test_settled_steps_are_grouped_by_length_and_the_others_kept_apart():
    h = np.array([0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 0.3, 1.0, 1.0])
    starts, run = settled_runs(h, 3)  # steps 0-2 before the inputs settle: each its own
    assert starts.tolist() == [0, 1, 2, 3, 6, 7]
    assert run.tolist() == [0, 1, 2, 3, 3, 3, 4, 5, 5]
    assert [h[starts[r]] for r in run] == h.tolist()  # every step gets a propagator of its own length
    everything, each = settled_runs(h, len(h))
    assert everything.tolist() == each.tolist() == list(range(len(h)))


def test_step_nodes_are_the_output_times_and_the_breakpoints_between_them_subdivided():
    """The nodes hold every output time and every breakpoint strictly between the first and last
    output (none, one, one in the last gap, several with duplicates), none outside them, increasing,
    no step longer than the cap."""
    t = np.arange(0.0, 10.5, 1.0)
    outside = [-1.0, 0.0, 10.0, 12.0]
    for inside in ([], [3.25], [9.7], [7.7, 3.25, 7.7]):
        nodes = step_nodes(t, np.array(inside + outside), 0.6)
        assert set(t) | set(inside) <= set(nodes)
        assert nodes[0] == 0.0 and nodes[-1] == 10.0
        assert np.all(np.diff(nodes) > 0) and np.diff(nodes).max() <= 0.6
    assert np.array_equal(step_nodes(t, np.zeros(0), 1.0), t)  # a gap equal to the cap is one step


def test_length_limited_steps_follow_the_length_timescale_at_both_ends():
    """l(t) = 20 - 10 cos(t / 5), from rest: each gap of the given nodes split into the fewest steps
    no longer than min(l) / max(|l'|) at the gap's two ends over STEPS_PER_LENGTH_TIMESCALE, speeding
    up and slowing down, the given nodes kept; at rest (l' = 0 at every node) the nodes unchanged,
    without a division warning."""
    def kinematics(t):
        return 20 - 10 * np.cos(t / 5), 2 * np.sin(t / 5), 0.4 * np.cos(t / 5)

    given = np.linspace(0.0, 30.0, 7)
    nodes = length_limited(given, kinematics)
    length, speed, _ = kinematics(given)
    limit = np.minimum(length[:-1], length[1:]) / np.maximum(abs(speed[:-1]), abs(speed[1:]))
    gap = np.searchsorted(given, nodes[:-1], side="right") - 1
    assert set(given) <= set(nodes) and np.all(np.diff(nodes) <= limit[gap] / STEPS_PER_LENGTH_TIMESCALE * (1 + 1e-12))
    assert len(nodes) > 3 * len(given)  # the check is not trivial
    fewest = np.ceil(np.diff(given) / (limit / STEPS_PER_LENGTH_TIMESCALE)).astype(int)
    assert np.array_equal(np.bincount(gap, minlength=len(given) - 1), fewest)  # and no more than needed
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.array_equal(length_limited(given, lambda t: (np.full_like(t, 20.0), 0 * t, 0 * t)), given)


def test_the_row_blocked_products_are_the_plain_product():
    """small_matmul (a @ b) and small_matmul_t ((a @ b).T, contiguous) in row blocks of at most 2^18
    multiply-adds, against einsum's sum over k: a product of one block, and of 17 (62 rows each for a
    60 x 70 b, the last one partial)."""
    rng = np.random.default_rng(3)
    for rows, k, m in ((40, 6, 5), (1000, 60, 70)):
        a, b = rng.normal(size=(rows, k)), rng.normal(size=(k, m))
        want = np.einsum("nk,km->nm", a, b)
        got, got_t = small_matmul(a, b), small_matmul_t(a, b)
        assert got.shape == (rows, m) and got_t.shape == (m, rows) and got_t.flags.c_contiguous
        scale = np.abs(want).max()  # round-off of another summation order: measured 4e-16 of it
        assert np.abs(got - want).max() < 2e-15 * scale and np.abs(got_t - want.T).max() < 2e-15 * scale


def test_output_windows_end_every_chunk_of_outputs_and_hold_the_decay():
    """output_windows on s' = -s, one run, the output times the step nodes (1 s apart): the windows end
    at outputs c, 2c, ... and at the last (the first window holds output 0 too); their states are
    exp(-t). Chunks of 5 of 12 outputs, of 5 of 10 (the last output a chunk's end), of 1, one window
    (None) of 4 and of 2 outputs, and a run of a single output."""
    cases = ((12, 5, [5, 10, 11]), (10, 5, [5, 9]), (4, 1, [1, 2, 3]), (4, None, [3]), (2, None, [1]), (1, 5, [0]))
    for count, chunk, ends in cases:
        t = np.arange(float(count))
        run = np.arange(max(count - 1, 0))
        windows = list(output_windows(t, t, np.ones((1, 1)), lambda lo, hi: np.full((hi - lo, 1, 1, 1), np.exp(-1.0)),
                                      run, chunk))
        assert [w[1][-1] for w in windows] == [t[e] for e in ends], (count, chunk)
        assert [w[0] for w in windows] == [e / max(count - 1, 1) for e in ends]
        times = np.concatenate([w[1] for w in windows])
        assert np.array_equal(times, t)
        states = np.concatenate([w[2] for w in windows])
        assert states.shape == (count, 1, 1) and np.allclose(states[:, 0, 0], np.exp(-t), rtol=1e-14, atol=0)


def test_output_windows_name_the_first_non_finite_state():
    """A propagator that makes the state NaN from the step starting at 3 s: the run stops with the
    node where the state first is not finite, and ``where``'s words about it when given."""
    t = np.arange(8.0)

    def propagators(lo, hi):
        E = np.full((hi - lo, 1, 1, 1), np.exp(-1.0))
        E[np.arange(lo, hi) >= 3] = np.nan
        return E

    for where, words in ((None, ""), (lambda i: f" (node {i})", " (node 4)")):
        with pytest.raises(DivergenceError, match=re.escape(f"non-finite state at t = 4 s{words}") + "$"):
            list(output_windows(t, t, np.ones((1, 1)), propagators, np.arange(7), 3, where=where))


def test_balancing_is_the_power_of_two_nearest_each_oscillators_frequency_and_1_at_rest():
    """The factor of coordinate k of s = [q, q', 1] is 2^round(log2(sqrt(|X_q'k qk| / |X_qk q'k|))):
    for an oscillator q'' = -w^2 q stepped by h (entries h and -w^2 h), the power of two nearest w
    on a log scale; 1 for a coordinate whose pair holds a zero (at rest, or constant), without a
    division warning."""
    w = np.array([3.0, 0.3, 40.0, 5.0, 1.0])
    X = np.zeros((1, 11, 11))
    X[0, np.arange(5), 5 + np.arange(5)] = 0.1
    X[0, 5 + np.arange(5), np.arange(5)] = -w**2 * 0.1
    X[0, 8, 3] = 0.0  # the fourth oscillator's stiffness entry zero
    X[0, 4, 9] = X[0, 9, 4] = 0.0  # the fifth coordinate constant: both entries zero
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = balancing(X)
    assert np.array_equal(c, [[4.0, 0.25, 32.0, 1.0, 1.0]])


def test_the_exponentials_balance_each_oscillators_pair_before_exponentiating(monkeypatch):
    """Oscillators w = 3 and 40 rad/s stepped by h = 0.1 s (entries h and -w^2 h, a forcing column):
    the exponent handed to the matrix exponential has each pair's entries within sqrt(2) of w h
    (balanced by the power of two nearest w, on the q' coordinates), and its exponential is
    scipy's."""
    import wispsim.integrate as integrate

    w, h = np.array([3.0, 40.0]), 0.1
    X = np.zeros((1, 5, 5))
    X[0, [0, 1], [2, 3]] = h
    X[0, [2, 3], [0, 1]] = -w**2 * h
    X[0, [2, 3], 4] = [0.02, -0.05]
    handed = []
    clean = integrate.expm_batch
    monkeypatch.setattr(integrate, "expm_batch", lambda Y: handed.append(Y.copy()) or clean(Y))
    got = exponentials(X.copy())
    (Y,) = handed
    for k in range(2):
        for entry in (Y[0, k, 2 + k], -Y[0, 2 + k, k]):
            assert w[k] * h / math.sqrt(2) <= entry <= math.sqrt(2) * w[k] * h, (k, entry)
    assert np.abs(got[0] - expm(X[0])).max() < 1e-13 * np.abs(expm(X[0])).max()  # 4.8e-14


@pytest.mark.parametrize("theta", [1.0, 2.0])
def test_the_exponential_is_the_whole_taylor_polynomial_at_the_scaling_edge(theta):
    """Rotation generators (exp in closed form: cos, sin) of inf-norm exactly 1 (no squaring: the
    degree-16 polynomial alone) and 2 (one squaring): within 1e-14, the truncation 1/17! ~ 2.8e-15
    being the error (measured 2.8e-15 and 4.9e-15). Without its last term, Y^16 / 16!, the
    polynomial is 4.8e-14 off."""
    X = np.zeros((1, 5, 5))
    want = np.eye(5)
    for (i, j), w in (((0, 1), theta), ((2, 3), theta / 2)):
        X[0, i, j], X[0, j, i] = w, -w
        want[i, i] = want[j, j] = math.cos(w)
        want[i, j], want[j, i] = math.sin(w), -math.sin(w)
    assert np.abs(expm_batch(X)[0] - want).max() < 1e-14
