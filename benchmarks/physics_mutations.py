"""Six hand-made physics mutations, each applied to a copy of the committed tree, and the quick
selection's physics tests run on each copy: which tests fail (docs/testing.md, "The six physics
mutations").

    python benchmarks/physics_mutations.py            # all six, then the unmutated copy
    python benchmarks/physics_mutations.py 3 4        # just these
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MUTATIONS = {
    1: ("spin table: sign of omega_dot", "wispsim/motion.py",
        "interp.derivative()(tc), 0.0)", "-interp.derivative()(tc), 0.0)"),
    2: ("smooth profile: l_ddot halved", "wispsim/deployment.py",
        "accel = self.v * w * np.sin(2 * w * tc)", "accel = 0.5 * self.v * w * np.sin(2 * w * tc)"),
    3: ("Eq. 32: printed (-w3_dot - w1 w2)", "wispsim/equations.py",
        "M2 = ((-wd3 + w1 * w2) * dot(bW, q)", "M2 = ((-wd3 - w1 * w2) * dot(bW, q)"),
    4: ("K (Eq. 19): sign of w1 w2 U", "wispsim/equations.py",
        'K = (w3d * T + w1 * w2 * _g(tb, "U", n)', 'K = (w3d * T - w1 * w2 * _g(tb, "U", n)'),
    5: ("K (Eq. 19): sign of l_ddot E", "wispsim/equations.py",
        '- ddd * _g(tb, "E", n))', '+ ddd * _g(tb, "E", n))'),
    6: ("tip mass rho L instead of rho L / 2", "wispsim/chain.py",
        "m[0] = m[-1] = rho * L / 2", "m[0], m[-1] = rho * L, rho * L / 2"),
}
TESTS = ["tests/test_independent_derivation.py", "tests/test_physics.py", "tests/test_accuracy.py",
         "tests/test_nonlinear.py"]


def run(number: int | None) -> tuple[str, list[str]]:
    with tempfile.TemporaryDirectory(prefix="wispsim-mut-") as tmp:
        archive = subprocess.run(["git", "archive", "HEAD"], cwd=ROOT, check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        if number is not None:
            _, path, old, new = MUTATIONS[number]
            src = Path(tmp, path)
            text = src.read_text()
            assert text.count(old) == 1, (path, old)
            src.write_text(text.replace(old, new))
        env = dict(os.environ, PYTHONPATH=tmp)
        out = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-p", "no:randomly", "-q",
                              "-rf", "-m", "not browser and not slow", *TESTS], cwd=tmp, env=env,
                             capture_output=True, text=True).stdout
    failed = sorted(set(re.findall(r"^FAILED (\S+)", out, re.M)))
    return out.strip().splitlines()[-1], failed


def main(argv: list[str]) -> None:
    chosen = [int(a) for a in argv] or [*MUTATIONS, None]
    for number in chosen:
        summary, failed = run(number)
        name = MUTATIONS[number][0] if number is not None else "unmutated"
        print(f"{name}: {summary}")
        for test in failed:
            print(f"    {test}")


if __name__ == "__main__":
    main(sys.argv[1:])
