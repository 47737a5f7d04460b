"""Independent reference implementations used as test oracles.

These are deliberately naive: lifted N×N matrices (small N only), brute-force enumeration of
active sets, plain loops. They share no code with the library beyond numpy/scipy.
"""

from __future__ import annotations

import itertools

import numpy as np
import scipy.signal as ss


def lifted(b, a, N):
    """Lower-triangular Toeplitz matrix of the filter b(q⁻¹)/a(q⁻¹) (N×N), from its impulse response."""
    imp = np.zeros(N)
    imp[0] = 1.0
    h = ss.lfilter(b, a, imp)
    M = np.zeros((N, N))
    for k in range(N):
        M[k:, k] = h[: N - k]
    return M


def eq12_update(J, Psi, e_j, theta_j, We, Wf, Wdf):
    """Eq. (12) of the paper literally, with lifted matrices: θ = L e_j + Q θ_j.

    J is the lifted S·G0 (N×N); We, Wf, Wdf are N×N weighting matrices.
    """
    R = Psi.T @ (J.T @ We @ J + Wf + Wdf) @ Psi
    L = np.linalg.solve(R, Psi.T @ J.T @ We)
    Q = np.linalg.solve(R, Psi.T @ (J.T @ We @ J + Wdf) @ Psi)
    return L @ e_j + Q @ theta_j


def qp_by_enumeration(P, q, A, l, u):
    """Exact solution of min ½xᵀPx + qᵀx s.t. l ≤ Ax ≤ u by trying every active set (tiny problems).

    Returns (x, y) with y in OSQP's sign convention; raises if no KKT point is found.
    """
    n, m = q.shape[0], A.shape[0]
    best = None
    for k in range(0, min(n, m) + 1):
        for rows in itertools.combinations(range(m), k):
            for sides in itertools.product((1, -1), repeat=k):
                b = np.array([u[r] if s > 0 else l[r] for r, s in zip(rows, sides)])
                if np.any(~np.isfinite(b)):
                    continue
                Aw = A[list(rows)] if k else np.zeros((0, n))
                K = np.block([[P, Aw.T], [Aw, np.zeros((k, k))]])
                try:
                    sol = np.linalg.solve(K, np.concatenate([-q, b]))
                except np.linalg.LinAlgError:
                    continue
                x, lam = sol[:n], sol[n:]
                ax = A @ x
                if np.any(ax > u + 1e-10) or np.any(ax < l - 1e-10):
                    continue
                if k and np.any(np.array(sides) * lam < -1e-12):
                    continue
                y = np.zeros(m)
                y[list(rows)] = lam
                val = 0.5 * x @ P @ x + q @ x
                if best is None or val < best[2] - 1e-14:
                    best = (x, y, val)
    if best is None:
        raise RuntimeError("no KKT point found")
    return best[0], best[1]


def mass_damper_poly(m, d, Ts):
    """Denominator of G = 1/(m δ² + d δ) in ascending powers of q⁻¹ (δ = (1 − q⁻¹)/Ts)."""
    return np.array([m / Ts**2 + d / Ts, -2 * m / Ts**2 - d / Ts, m / Ts**2])


def pd_poly(kp, kd, Ts):
    """C = kp + kd δ in ascending powers of q⁻¹."""
    return np.array([kp + kd / Ts, -kd / Ts])


def closed_loop_polys(m, d, kp, kd, Ts):
    """(num_S, num_SG0, den) of the mass–damper with a PD controller."""
    aG = mass_damper_poly(m, d, Ts)
    bC = pd_poly(kp, kd, Ts)
    den = aG.copy()
    den[: bC.size] += bC
    return aG, np.array([1.0]), den


