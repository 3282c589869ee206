"""The models, one module each, over the shared inputs (``wispsim.inputs``):

- ``chain``: the paper's linear chain (Eqs. 1-32), the fast path;
- ``nonlinear``: the exact large-deflection chain (docs/nonlinear.md), the check;
- ``beam``: the continuous beam on its time-varying domain (docs/model.md, "The continuous beam").

Each exposes ``simulate(inputs, method)``, ``stream(inputs, chunk_points)`` and
``spinning_frequencies(scenario, length)``; ``wispsim.simulate`` picks one by ``scenario.model``.
What the two linear models share sits beside them: ``entry_points`` (their ``simulate``,
``simulate_batch`` and ``stream`` over a windowed fast path) and ``frozen`` (the equations with
their coefficients held at one time: the steady-spin initial state and the natural frequencies).
"""
