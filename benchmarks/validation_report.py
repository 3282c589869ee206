"""Regenerate docs/validation.md: the model against independent truths, with the numbers.

Run: .venv/bin/python benchmarks/validation_report.py [--with-reference]
Every number below is computed by this script from wispsim and from the independent references in
tests/truths/ (continuum finite elements, closed forms); nothing is typed by hand.
"""

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import wispsim  # noqa: E402
from truths import continuum, growing_beam  # noqa: E402
from wispsim.chain import stiffness_matrix  # noqa: E402
from wispsim.modal import plane_modes  # noqa: E402
from wispsim import spinning_frequencies  # noqa: E402
from wispsim.inputs import ScenarioInputs  # noqa: E402
from wispsim.models import beam, chain  # noqa: E402

RHO, EI = 0.3644, continuum.wisp_EI()
BETA_L = np.array([1.87510407, 4.69409113, 7.85475744])
LINKS = (5.0, 2.5, 1.0, 0.5)


def table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(rows_i) + " |" for rows_i in rows]
    return "\n".join(out)


def static_section():
    rows = []
    for n in (3, 5, 10, 29):
        L, F = 5.0, 1.0
        x = np.linalg.solve(stiffness_matrix(n, EI, L), np.eye(n)[0] * F)
        ell = (n + 1) * L
        tip = continuum.static_tip_deflection(EI, ell, F)
        p2 = continuum.cantilever_deflection(EI, ell, F, ell - L)
        rows.append([str(n), f"{x[0]:.6e}", f"{tip:.6e}", f"{abs(x[0] / tip - 1):.1e}", f"{abs(x[1] / p2 - 1):.1e}"])
    return table(["n", "chain tip (m/N)", "cantilever F l^3/3EI", "rel. error tip", "rel. error P2"], rows)


def frequency_section():
    ell = 150.0
    exact = BETA_L**2 * math.sqrt(EI / (RHO * ell**4))
    rows = []
    for L in (15.0, 5.0, 2.5, 1.0, 0.5):
        n = int(round(ell / L)) - 1
        w = np.sqrt(plane_modes(n, RHO, EI, L, 3)[0])
        rows.append([f"{L:g}", str(n)] + [f"{wi:.6f} ({100 * (wi / e - 1):+.3f} %)" for wi, e in zip(w, exact)])
    rows.append(["continuum", "-"] + [f"{e:.6f}" for e in exact])
    return table(["L (m)", "n", "mode 1 rad/s", "mode 2 rad/s", "mode 3 rad/s"], rows)


def stiffening_section():
    rows = []
    ell = 50.0
    scale = math.sqrt(EI / (RHO * ell**4))
    for nondim in (0.5, 1.0, 2.0, 3.0):
        spin = nondim * scale
        flap, lag = continuum.rotating_frequencies(EI, RHO, ell, spin, 2, n_elements=60)
        ref = np.sort(np.concatenate([flap, lag]))
        for L in (2.5, 0.5):
            sc = wispsim.Scenario.from_dict({
                "chain": {"link_length_m": L, "modes": 4},
                "spin": {"kind": "constant", "omega_rad_s": [spin, 0.0, 0.0]},
                "deployment": {"operation": "fixed", "initial_length_m": ell, "hold_s": 10.0}})
            chain = spinning_frequencies(sc, ell)["spinning"][:4]
            err = np.abs(chain / ref - 1).max()
            rows.append([f"{nondim:g}", f"{spin:.4f}", f"{L:g}", ", ".join(f"{c:.4f}" for c in chain),
                         ", ".join(f"{r:.4f}" for r in ref), f"{100 * err:.3f} %"])
    return table(["spin / sqrt(EI/rho l^4)", "spin rad/s", "L (m)", "chain: lag1, flap1, lag2, flap2 (rad/s)",
                  "continuum FE", "max error"], rows)


def fig4_section():
    ref = continuum.fig4_reference()
    rows = []
    for L in LINKS:
        r = wispsim.simulate(wispsim.preset("fig4").with_overrides({"chain.link_length_m": L}))
        y = np.interp(r.t, ref["t"], ref["tip_y"])
        peak = np.abs(y).max()
        rows.append([f"{L:g}", str(int(r.n_links[0])), f"{np.abs(r.tip_y).max():.5f}",
                     f"{r.t[np.argmax(np.abs(r.tip_y))]:.0f}", f"{100 * (np.abs(r.tip_y).max() / peak - 1):+.3f} %",
                     f"{100 * np.sqrt(np.mean((r.tip_y - y) ** 2)) / peak:.3f} %"])
    rows.append(["continuum", "-", f"{np.abs(ref['tip_y']).max():.5f}", f"{ref['t'][np.argmax(np.abs(ref['tip_y']))]:.0f}",
                 "", ""])
    return table(["L (m)", "n*", "peak y1 (m)", "at t (s)", "peak vs continuum", "rms difference / peak"], rows)


def convergence_section():
    rows = []
    for name in ("fig4", "fig1", "fig2", "fig5", "fig6"):
        peaks = []
        for L in LINKS:
            s = wispsim.simulate(wispsim.preset(name).with_overrides({"chain.link_length_m": L})).summary
            peaks.append((s["peak_tip_x_m"], s["peak_tip_y_m"], s["peak_root_moment_Nm"]))
        peaks = np.array(peaks)
        finest = peaks[-1]
        for L, p in zip(LINKS, peaks):
            rel = [abs(a / b - 1) if b > 1e-12 else 0.0 for a, b in zip(p, finest)]
            rows.append([name, f"{L:g}", f"{p[0]:.4f}", f"{p[1]:.4f}", f"{p[2]:.3f}",
                         "-" if L == LINKS[-1] else f"{100 * max(rel):.2f} %"])
    return table(["case", "L (m)", "peak abs x1 (m)", "peak abs y1 (m)", "peak M (N m)", "max change vs L = 0.5 m"], rows)


def switch_section():
    rows = []
    for L in (5.0, 2.5, 1.0):
        sc = wispsim.preset("fig1").with_overrides({"chain.link_length_m": L, "output.dt_s": 0.05, "deployment.hold_s": 0.0})
        r = wispsim.simulate(sc)
        i = np.searchsorted(r.t, r.switch_times)
        jumps = np.abs(r.root_moment[i] - r.root_moment[i - 1])
        tip = np.abs(r.tip_y[i] - r.tip_y[i - 1])
        rows.append([f"{L:g}", str(len(r.switch_times)), f"{np.median(jumps):.3f}", f"{jumps.max():.3f}",
                     f"{r.root_moment.max():.3f}", f"{tip.max() * 1e3:.2f}"])
    return table(["L (m)", "switches", "median M jump (N m)", "max M jump (N m)", "peak M (N m)",
                  "max tip y1 jump (mm)"], rows)


def findings_section():
    base = wispsim.preset("fig1")
    runs = {n: wispsim.simulate(wispsim.preset(n)) for n in ("fig1", "fig2", "fig5", "fig6")}
    half = wispsim.simulate(base.with_overrides({"spin.omega_rad_s": [0.5 * w for w in base.spin["omega_rad_s"]]}))
    smooth = base.with_overrides({"deployment.profile": "smooth", "deployment.duration_s": 2000.0})
    slow, quick = wispsim.simulate(smooth), wispsim.simulate(smooth.with_overrides({"deployment.duration_s": 1000.0}))
    d600 = wispsim.simulate(base.with_overrides({"deployment.duration_s": 600.0}))
    r5 = runs["fig5"]
    hold = r5.t > r5.deployment_duration + 300
    lines = [
        f"- spin normal to the boom (fig1, fig2): peak |x1| = {np.abs(runs['fig1'].tip_x).max():.1e} m and "
        f"{np.abs(runs['fig2'].tip_x).max():.1e} m (the x-plane is not driven: the fast path leaves it at rest, the "
        "reference path, which integrates it, keeps it at round-off, tests/test_moving_planes.py), "
        f"peak |y1| = {runs['fig1'].summary['peak_tip_y_m']:.3f} m and "
        f"{runs['fig2'].summary['peak_tip_y_m']:.3f} m.",
        f"- halving the spin rate scales peak |y1| by {half.summary['peak_tip_y_m'] / runs['fig1'].summary['peak_tip_y_m']:.4f} "
        f"(linear: 0.5; the difference is centrifugal stiffening, second order in the rate).",
        f"- halving the deployment time (smooth profile, 2000 s -> 1000 s: twice the speed) scales peak |y1| by "
        f"{quick.summary['peak_tip_y_m'] / slow.summary['peak_tip_y_m']:.3f} (Coriolis load proportional to speed: 2).",
        f"- retraction deflects more than extrusion: peak |y1| {runs['fig2'].summary['peak_tip_y_m']:.3f} m vs "
        f"{runs['fig1'].summary['peak_tip_y_m']:.3f} m (figs. 2, 1); {runs['fig6'].summary['peak_tip_y_m']:.3f} m vs "
        f"{runs['fig5'].summary['peak_tip_y_m']:.3f} m (figs. 6, 5).",
        f"- with w3 = 0.1 w1 (fig5) the x1 whirl persists: over the last 300 s of hold |x1| reaches "
        f"{np.abs(r5.tip_x[hold]).max():.3f} m (peak {r5.summary['peak_tip_x_m']:.3f} m) and M stays above "
        f"{r5.root_moment[hold].min():.2f} N m (fig1: M falls to {runs['fig1'].root_moment[runs['fig1'].t > runs['fig1'].deployment_duration + 300].max():.3f} N m); "
        f"peak M {r5.summary['peak_root_moment_Nm']:.2f} vs {runs['fig1'].summary['peak_root_moment_Nm']:.2f} N m.",
        f"- a 600 s extrusion: peak |y1| {d600.summary['peak_tip_y_m']:.2f} m, peak M {d600.summary['peak_root_moment_Nm']:.1f} N m "
        f"({100 * d600.summary['root_moment_ratio']:.0f} % of allowable), largest link rotation "
        f"{d600.summary['peak_link_rotation_rad']:.3f} rad (1387 s: {runs['fig1'].summary['peak_link_rotation_rad']:.3f} rad).",
    ]
    return "\n".join(lines)


def _peaks(r):
    s = r.summary
    return np.array([s["peak_tip_x_m"], s["peak_tip_y_m"], s["peak_root_moment_Nm"]])


def models_section():
    """Preset x {chain L = 5, 1, 0.5 m; beam nu = 4, 8}: peaks and compute times (each model alone)."""
    rows = []
    for name in ("fig1", "fig2", "fig4", "fig5", "fig6"):
        base = wispsim.preset(name)
        cases = [(f"chain L = {L:g} m", chain, base.with_overrides({"chain.link_length_m": L})) for L in (5.0, 1.0, 0.5)]
        cases += [(f"beam nu = {nu}", beam, base.with_overrides({"model": "continuum", "chain.modes": nu})) for nu in (4, 8)]
        for label, module, sc in cases:
            module.simulate(ScenarioInputs(sc))  # warm (chain tables built)
            start = time.perf_counter()
            p = _peaks(module.simulate(ScenarioInputs(sc)))
            elapsed = time.perf_counter() - start
            rows.append([name, label, f"{p[0]:.4f}", f"{p[1]:.4f}", f"{p[2]:.3f}", f"{elapsed * 1e3:.1f}"])
    return table(["case", "model", "peak abs x1 (m)", "peak abs y1 (m)", "peak M (N m)", "time (ms, warm)"], rows)


def chain_limit_section():
    """The beam (nu = 4) against the chain's L -> 0 limit: Richardson on O(L) from L = 0.5, 0.25 m,
    uncertainty = difference to the same extrapolation from L = 1, 0.5 m (as tests/test_beam.py)."""
    rows = []
    for name in ("fig1", "fig2", "fig5", "fig6"):
        for zeta in (0.05, 0.01):
            sc = wispsim.preset(name).with_overrides({"chain.damping_ratio": zeta})
            p = {L: _peaks(chain.simulate(ScenarioInputs(sc.with_overrides({"chain.link_length_m": L}))))
                 for L in (1.0, 0.5, 0.25)}
            limit = 2 * p[0.25] - p[0.5]
            unc = np.abs(2 * p[0.5] - p[1.0] - limit)
            b = _peaks(beam.simulate(ScenarioInputs(sc.with_overrides({"model": "continuum"}))))
            cells = []
            for i in range(3):
                if limit[i] < 1e-6 * limit.max():
                    cells.append("~0")
                else:
                    cells.append(f"{b[i]:.4g} vs {limit[i]:.4g} +- {unc[i]:.2g} ({100 * (b[i] / limit[i] - 1):+.2f} %)")
            rows.append([name, f"{zeta:g}"] + cells)
    return table(["case", "zeta", "abs x1: beam vs chain limit (m)", "abs y1 (m)", "M (N m)"], rows)


def deployment_truth_section():
    """Both models against the growing-mesh finite-element beam (tests/truths/growing_beam.py), a truth
    that is neither model: the paper's deployments at zeta = 0.05 and 0.01."""
    rows = []
    for name in ("fig1", "fig2", "fig5", "fig6"):
        for zeta in (0.05, 0.01):
            truth = growing_beam.peaks(growing_beam.paper_case(name, zeta=zeta))
            t = np.array([truth["x1"], truth["y1"], truth["M"]])
            sc = wispsim.preset(name).with_overrides({"chain.damping_ratio": zeta})
            b = _peaks(beam.simulate(ScenarioInputs(sc.with_overrides({"model": "continuum"}))))
            c = _peaks(chain.simulate(ScenarioInputs(sc)))
            cells = []
            for i in range(3):
                if t[i] < 1e-6 * t.max():
                    cells.append("~0")
                else:
                    cells.append(f"{t[i]:.5g}: beam {100 * (b[i] / t[i] - 1):+.2f} %, chain L = 5 m "
                                 f"{100 * (c[i] / t[i] - 1):+.1f} %")
            rows.append([name, f"{zeta:g}"] + cells)
    return table(["case", "zeta", "abs x1: truth (m), models vs truth", "abs y1 (m)", "M (N m)"], rows)


def beam_convergence_section():
    """Peaks of the beam against nu, and the root moment two ways: from the inertia loads (the model,
    Eq. B9) and from the modal sum EI v''(0) plus the damping moment (Eq. B10)."""
    rows = []
    for name in ("fig1", "fig5"):
        runs = {nu: wispsim.simulate(wispsim.preset(name).with_overrides({"model": "continuum", "chain.modes": nu}))
                for nu in (2, 4, 6, 8, 12, 16)}
        best = runs[16]
        ref_m = best.root_moment.max()
        for nu in (2, 4, 6, 8, 12):
            r = runs[nu]
            m1, m2 = beam.elastic_moment(r)
            modal = np.hypot(m1, m2).max()
            p, pb = _peaks(r), _peaks(best)
            dev = [f"{100 * (a / c - 1):+.3f} %" if c > 1e-9 else "-" for a, c in zip(p, pb)]
            rows.append([name, str(nu), f"{p[0]:.5f} ({dev[0]})", f"{p[1]:.5f} ({dev[1]})",
                         f"{p[2]:.4f} ({dev[2]})", f"{modal:.4f} ({100 * (modal / ref_m - 1):+.2f} %)"])
    return table(["case", "nu", "peak abs x1 (m) (vs nu = 16)", "peak abs y1 (m)", "peak M, inertia loads (N m)",
                  "peak M, modal sum EI v''(0) (N m)"], rows)


def reference_section():
    rows = []
    for name in ("fig1", "fig2", "fig4", "fig5", "fig6"):
        sc = wispsim.preset(name)
        start = time.perf_counter()
        fast = wispsim.simulate(sc)
        t_fast = time.perf_counter() - start
        start = time.perf_counter()
        ref = wispsim.simulate(sc, method="reference")
        t_ref = time.perf_counter() - start
        devs = []
        for sig in ("tip_x", "tip_y", "root_moment"):
            peak = np.abs(getattr(ref, sig)).max()
            devs.append(np.abs(getattr(fast, sig) - getattr(ref, sig)).max() / peak if peak > 1e-12 else 0.0)
        rows.append([name] + [f"{d:.1e}" for d in devs] + [f"{t_fast * 1e3:.0f} ms", f"{t_ref:.1f} s"])
    return table(["case", "x1 max dev / peak", "y1", "M", "fast", "reference"], rows)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--with-reference", action="store_true", help="also run the slow reference path on every preset")
    ap.add_argument("--out", default=str(ROOT / "docs" / "validation.md"))
    args = ap.parse_args()
    parts = [
        "# Validation",
        "",
        "Generated by `benchmarks/validation_report.py` (do not edit by hand). The truths are computed "
        "independently of the solver: closed forms, an Euler-Bernoulli finite-element continuum model in the "
        "rotating frame (`tests/truths/continuum.py`), and an exact particle-chain model in physical coordinates "
        "(`tests/truths/exact_chain.py`, compared in `tests/test_independent_derivation.py`: modal solver with all "
        "2n modes vs the numerically linearised exact chain, ~5e-9 of each peak for x1, y1, M1, M2).",
        "",
        "## Static deflection under a tip force (Eqs. 3-5)",
        static_section(),
        "",
        "## Chain frequencies vs the cantilever (150 m, omega = 0)",
        frequency_section(),
        "",
        "## Centrifugal stiffening: spin about b1, fixed 50 m boom (Eq. 26 incl. G and K)",
        "Chain frequencies from `wispsim modes` (all 2n modes, first four shown) against rotating "
        "Euler-Bernoulli finite elements (flap: out of the rotation plane; lag: in it, lag^2 = flap^2 - spin^2).",
        stiffening_section(),
        "",
        "## Fig. 4: spin-up of the 150 m boom vs the continuum theory",
        "Continuum: 40 Hermite elements, 12 modes, 5 % modal damping, no rotatory inertia, 1 s output.",
        fig4_section(),
        "",
        "## Convergence in the link length L",
        "Fixed-length results (fig4) converge fast; deployments converge more slowly, O(L/l): the chain "
        "matches the beam's stiffness only at the end of each stage (docs/model.md). Choose L with this table.",
        convergence_section(),
        "",
        "## Stage switches: jumps of the root moment (fig1, nu = 4, 0.05 s output)",
        "A property of the model (the new chain is L longer than the outside length), shrinking with L. "
        "Peak-M values on an output grid may fall on a switch: the summary flags it.",
        switch_section(),
        "",
        "## The paper's findings",
        findings_section(),
        "",
        "## The continuous beam (model continuum) and the chain",
        "The beam itself (docs/model.md, 'The continuous beam'); the chain converges to it as L -> 0. Each model "
        "alone (a chain run through `wispsim.simulate` also runs the beam for its `discretization_error`); times on "
        "a shared machine, warm.",
        models_section(),
        "",
        "### Against the chain's own limit L -> 0",
        "Chain at L = 1, 0.5, 0.25 m extrapolated linearly in L (its error is O(L), docs/model.md) from the two "
        "finest; the +- is the difference to the extrapolation from L = 1, 0.5 m (large where the chain's peak sits "
        "on a switch jump). The bar in `tests/test_beam.py`: 1 %, or the limit's uncertainty where larger.",
        chain_limit_section(),
        "",
        "### Against a finite-element beam whose mesh grows and shrinks at the exit",
        "The deployment truth `tests/truths/growing_beam.py` (imports nothing from wispsim): Euler-Bernoulli "
        "elements on a mesh that follows the material, a root element of exact moving length at the exit, split "
        "on extrusion and dropped on retraction, generalised-alpha steps (h = 2.5 m, 0.1 s; converged to < 0.1 % "
        "in mesh, step and the number of damped modes, `tests/test_truths_growing_beam.py`). Where the chain's "
        "extrapolated limit is uncertain (a peak on a switch jump, fig6 at zeta = 0.01), the truth decides.",
        deployment_truth_section(),
        "",
        "### Convergence in the number of modes nu",
        "The root moment from the inertia loads along the beam converges much faster than the modal sum of the "
        "curvature at the clamp (which includes the modal damping's moment so both estimate the same quantity).",
        beam_convergence_section(),
    ]

    if args.with_reference:
        parts += ["", "## Fast path vs reference path (DOP853, rtol 1e-10)", reference_section()]
    Path(args.out).write_text("\n".join(parts) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
