"""Per-n modal analysis (step 1) and modal sums (Eqs. 10-17), cached.

At omega = 0 and fixed d the x- and y-planes decouple and share the mass matrix diag(m_1..m_n);
their stiffnesses differ only by the factor EJ/EI, so one symmetric pentadiagonal eigenproblem
per n gives both planes' mode shapes (banded solver, only the nu/2 lowest modes).
Modes are mass-normalised, tip component >= 0, ordered x1, y1, x2, y2, ... (A: x-part, B: y-part;
an x-mode has a zero B column).

Tables depend only on (rho, EI, EJ, L, nu, n range): they are cached in memory and on disk
(``$WISPSIM_CACHE``, default ``~/.cache/wispsim``), so changing spin, profile or damping never
rebuilds them.
"""

from __future__ import annotations

import hashlib
import os
import threading
from collections import OrderedDict
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from scipy.linalg import eig_banded

from .chain import particle_masses, spring_moduli

TABLE_VERSION = 5


def plane_modes(n: int, rho: float, EI: float, L: float, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Lowest ``count`` (<= n) eigenpairs of K phi = Omega^2 M phi for one plane.

    Returns (Omega^2 (count,), phi (n, count)) with phi^T M phi = I and phi[0] >= 0. The stiffness
    C^T diag(K) C is assembled directly in banded form (bandwidth 2) from the joint-rotation
    operator theta_i = (x_i - 2x_{i+1} + x_{i+2})/L.
    """
    m = particle_masses(n, rho, L)[:n]
    k = spring_moduli(n, EI, L)
    kp = np.concatenate([[0.0, 0.0], k])  # kp[a + 2] = k[a]; k[-1] = k[-2] = 0
    a = np.arange(n)
    diag = (kp[a + 2] + 4 * kp[a + 1] + kp[a]) / L**2
    sub1 = -2 * (kp[a[:-1] + 2] + kp[a[:-1] + 1]) / L**2
    sub2 = kp[a[:-2] + 2] / L**2
    s = 1 / np.sqrt(m)
    band = np.zeros((3, n))
    band[0] = diag * s * s
    band[1, : n - 1] = sub1 * s[:-1] * s[1:]
    band[2, : max(n - 2, 0)] = sub2 * s[:-2] * s[2:]
    lam, u = eig_banded(band, lower=True, select="i", select_range=(0, count - 1))
    phi = u * s[:, None]
    phi *= np.where(phi[0] < 0, -1.0, 1.0)
    return lam, phi


@dataclass
class ModalTables:
    """Stacked per-n tables for n = first..n_max (row n - first; a run's tables start at 1, a frozen
    chain's, for its frequencies, hold its own n alone). Arrays over modes have length nu."""

    rho: float
    EI: float
    EJ: float
    L: float
    nu: int
    n_max: int
    omega: np.ndarray  # (N, nu) Omega_i
    A: np.ndarray  # (N, n_max, nu) x-part of the modal matrix, zero-padded below row n
    B: np.ndarray  # (N, n_max, nu)
    A_sum: np.ndarray  # (N, nu) Eq. 10
    B_sum: np.ndarray  # (N, nu) Eq. 11
    A_h: np.ndarray  # (N, nu) sum_k m_k h_k A_ki, h_k = (n-k+1)L, so sum m_k Z_k A_ki = d A_sum + A_h
    B_h: np.ndarray
    R: np.ndarray  # (N, nu, nu) Eq. 12
    S: np.ndarray  # Eq. 13
    T: np.ndarray  # Eq. 14
    U: np.ndarray  # Eq. 15
    E: np.ndarray  # Eq. 17 (with C_kij of Eq. 16)
    E_h: np.ndarray  # sum_k m_k C_kij h_k, so sum m_k C_kij Z_k = d E + E_h
    mass: np.ndarray  # (N,) sum_k m_k (k = 1..n)
    mass_h: np.ndarray  # sum m_k h_k
    mass_h2: np.ndarray  # sum m_k h_k^2
    up: np.ndarray  # (N, nu, nu) q_{n+1} = up[n] q_n at an extrusion switch (Eqs. 21-25)
    down: np.ndarray  # (N, nu, nu) q_{n-1} = down[n] q_n at a retraction switch
    first: int = 1  # the stage of row 0

    def phi(self, n: int) -> np.ndarray:
        """Phi_n of Eq. 21: (2n, nu), x rows then y rows."""
        return np.vstack([self.A[n - self.first, :n], self.B[n - self.first, :n]])

    def restricted(self, coords: np.ndarray) -> "ModalTables":
        """The tables over the modal coordinates ``coords`` only (for a plane at rest left out,
        ``ScenarioInputs.moving_planes``); these tables when that is all of them. Kept on this
        object per coordinate set: a long chain's A and B are large."""
        if len(coords) == self.nu:
            return self
        key = tuple(int(c) for c in coords)
        kept = self.__dict__.setdefault("_restricted", {})
        if key not in kept:
            c = np.asarray(key, int)
            per_mode = {f.name: getattr(self, f.name)[..., c] for f in fields(self)
                        if f.name in ("omega", "A", "B", "A_sum", "B_sum", "A_h", "B_h")}
            pairs = {f.name: getattr(self, f.name)[:, c[:, None], c] for f in fields(self)
                     if f.name in ("R", "S", "T", "U", "E", "E_h", "up", "down")}
            kept[key] = ModalTables(self.rho, self.EI, self.EJ, self.L, len(c), self.n_max, mass=self.mass,
                                    mass_h=self.mass_h, mass_h2=self.mass_h2, first=self.first, **per_mode, **pairs)
        return kept[key]


def modal_sums(A: np.ndarray, B: np.ndarray, m: np.ndarray, L: float) -> dict:
    """Eqs. 10-17 for one n. A, B: (n, nu); m: (n,) masses m_1..m_n."""
    n = A.shape[0]
    h = (n - np.arange(n)) * L  # h_k = (n - k + 1) L
    dA = A - np.vstack([A[1:], np.zeros((1, A.shape[1]))])  # A_l - A_{l+1}, A_{n+1} = 0
    dB = B - np.vstack([B[1:], np.zeros((1, B.shape[1]))])
    # C_kij = sum_{l>=k} (dA_li dA_lj + dB_li dB_lj)/L (Eq. 16), so sum_k w_k C_kij = sum_l W_l D_lij
    # with W_l = sum_{k<=l} w_k.
    W_m = np.cumsum(m)
    W_mh = np.cumsum(m * h)

    def weighted(W):
        return ((W[:, None] * dA).T @ dA + (W[:, None] * dB).T @ dB) / L

    mA, mB = m[:, None] * A, m[:, None] * B
    return dict(
        A_sum=m @ A, B_sum=m @ B, A_h=(m * h) @ A, B_h=(m * h) @ B,
        R=A.T @ mA, S=B.T @ mB, T=B.T @ mA - A.T @ mB, U=A.T @ mB + B.T @ mA,
        E=weighted(W_m), E_h=weighted(W_mh),
        mass=m.sum(), mass_h=(m * h).sum(), mass_h2=(m * h * h).sum(),
    )


def reprojection(phi_from: np.ndarray, phi_to: np.ndarray, n_from: int, n_to: int) -> np.ndarray:
    """Matrix P with q_to = P q_from: least-squares fit (Eqs. 22-23) of the new chain's modes to the
    old chain's physical state.

    Extrusion (n_to = n_from + 1): particles keep their tip-counted index and the particle leaving the
    axis, P_{n+1}, starts with zero lateral displacement and velocity. Retraction (n_to = n_from - 1):
    the old P_n goes onto the axis, its x, y are dropped.
    """
    nu = phi_from.shape[1]
    xs, ys = phi_from[:n_from], phi_from[n_from:]
    keep = min(n_from, n_to)
    delta = np.zeros((2 * n_to, nu))
    delta[:keep], delta[n_to : n_to + keep] = xs[:keep], ys[:keep]
    return np.linalg.pinv(phi_to) @ delta


def build_tables(rho: float, EI: float, EJ: float, L: float, nu: int, n_max: int, first: int = 1) -> ModalTables:
    """Modal analysis and sums for n = first..n_max (nu/2 modes per plane; fewer columns are zero
    when n < nu/2). The switch matrices reach only stages in the tables: up at n_max and down at
    ``first`` are zero."""
    p = nu // 2
    stages = range(first, n_max + 1)
    N = len(stages)
    omega = np.zeros((N, nu))
    A = np.zeros((N, n_max, nu))
    B = np.zeros((N, n_max, nu))
    sums = {k: [] for k in ("A_sum", "B_sum", "A_h", "B_h", "R", "S", "T", "U", "E", "E_h", "mass", "mass_h", "mass_h2")}
    ratio = np.sqrt(EJ / EI)
    for row, n in enumerate(stages):
        c = min(p, n)
        lam, phi = plane_modes(n, rho, EI, L, c)
        w = np.sqrt(np.maximum(lam, 0.0))
        omega[row, 0 : 2 * c : 2] = w
        omega[row, 1 : 2 * c : 2] = w * ratio
        A[row, :n, 0 : 2 * c : 2] = phi
        B[row, :n, 1 : 2 * c : 2] = phi
        s = modal_sums(A[row, :n], B[row, :n], particle_masses(n, rho, L)[:n], L)
        for k in sums:
            sums[k].append(s[k])
    up = np.zeros((N, nu, nu))
    down = np.zeros((N, nu, nu))
    phis = [np.vstack([A[row, :n], B[row, :n]]) for row, n in enumerate(stages)]
    for row, n in enumerate(stages):
        if n < n_max:
            up[row] = reprojection(phis[row], phis[row + 1], n, n + 1)
        if n > first:
            down[row] = reprojection(phis[row], phis[row - 1], n, n - 1)
    return ModalTables(rho, EI, EJ, L, nu, n_max, omega, A, B, up=up, down=down, first=first,
                       **{k: np.array(v) for k, v in sums.items()})


_MEMORY: "OrderedDict[str, ModalTables]" = OrderedDict()
_LOCK = threading.Lock()
_MEMORY_SLOTS = 12


def _cache_dir() -> Path | None:
    root = os.environ.get("WISPSIM_CACHE", str(Path.home() / ".cache" / "wispsim"))
    if root.lower() in ("", "off", "none"):
        return None
    return Path(root)


def tables(rho: float, EI: float, EJ: float, L: float, nu: int, n_max: int) -> ModalTables:
    """Cached ``build_tables``: memory first, then disk, then build (and store). Thread-safe.

    A request for n_max is served by any cached table with the same boom, L and nu covering it.
    """
    key = hashlib.sha1(repr((TABLE_VERSION, float(rho), float(EI), float(EJ), float(L), int(nu))).encode()).hexdigest()[:20]
    with _LOCK:
        hit = _MEMORY.get(key)
        if hit is not None and hit.n_max >= n_max:
            _MEMORY.move_to_end(key)
            return hit
    found = _load(key, n_max)
    if found is None:
        found = build_tables(rho, EI, EJ, L, nu, n_max)
        _store(key, found)
    with _LOCK:
        _MEMORY[key] = found
        _MEMORY.move_to_end(key)
        while len(_MEMORY) > _MEMORY_SLOTS:
            _MEMORY.popitem(last=False)
    return found


def _load(key: str, n_max: int) -> ModalTables | None:
    root = _cache_dir()
    if root is None:
        return None
    path = root / f"modal-{key}.npz"
    try:
        with np.load(path) as z:
            if int(z["n_max"]) < n_max:
                return None
            kw = {f.name: z[f.name] for f in fields(ModalTables)}
    except (OSError, KeyError, ValueError, EOFError):
        return None
    for name in ("rho", "EI", "EJ", "L"):
        kw[name] = float(kw[name])
    kw["nu"], kw["n_max"], kw["first"] = int(kw["nu"]), int(kw["n_max"]), int(kw["first"])
    return ModalTables(**kw)


def _store(key: str, t: ModalTables) -> None:
    root = _cache_dir()
    if root is None:
        return
    try:
        root.mkdir(parents=True, exist_ok=True)
        tmp = root / f".modal-{key}.{os.getpid()}.{threading.get_ident()}.npz"
        np.savez(tmp, **{f.name: getattr(t, f.name) for f in fields(ModalTables)})
        os.replace(tmp, root / f"modal-{key}.npz")  # atomic: readers never see half a file
    except OSError:
        pass
