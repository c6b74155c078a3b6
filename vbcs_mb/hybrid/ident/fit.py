"""From the experiment's record to a model: frequency responses, a state-space fit, its order and modes.

1. **Frequency response** at the multisine's lines (:func:`frf`): each block's measured periods
   are transformed (DFT) and averaged, and G = Y T^T / (n_b x_k) (:mod:`.excite`). With two or
   more periods the bins between the lines estimate the noise: ``noise`` is the variance of
   the averaged G, per line and channel (0 from noiseless data). What does not die out within
   the first period (an undamped specimen rings for ever) is fitted as a transient term.
2. **State space** (:func:`subspace`): the frequency-domain subspace method of McKelvey, Akcay
   and Ljung (IEEE TAC 1996): with W_l = [1, z_l, .., z_l^(q-1)], z_l = e^(i 2 pi f_l dt), the
   rows of [W_l (x) G_l] with those of [W_l (x) I] projected out span the extended
   observability matrix of (A, C); its n leading left singular vectors give Gamma, A from its
   shift invariance (Gamma_up A = Gamma_down), C its first block; then B and D by linear
   least squares on G_l = D + C (z_l I - A)^-1 B. Discrete at the loop's dt, so the hold,
   the delay and the end-of-step sample are in the model as they are in the loop.
3. **Order** (:func:`select_order`): every n up to ``n_max`` is fitted and scored by Akaike's
   criterion N log(V_n) + 2 p_n, V_n the mean squared residual (floored at the noise
   variance and at (1e-3)^2 of the response: a model is not asked to fit below the data's own
   precision), p_n = n (n + m + r) + m r parameters, N the real data count; the smallest
   score wins.
4. **Modes** (:func:`modes`): the continuous poles lambda = ln(mu) / dt of A's eigenvalues mu,
   a complex pair as frequency |lambda| / 2 pi and damping -Re(lambda) / |lambda|.

>>> dt = 1e-3; f = np.arange(1.0, 101.0)
>>> z = np.exp(2j * np.pi * f * dt)
>>> p = np.exp(np.array([-20.0 + 150j, -20.0 - 150j]) * dt)    # a 24.08 Hz mode, 13.2 % damping
>>> G = (1 - p[0]) * (1 - p[1]) / ((z - p[0]) * (z - p[1]))
>>> fit = select_order(f, G[:, None, None], dt, n_max=6)
>>> fit.order, [(round(m["hz"], 2), round(m["damping"], 4)) for m in fit.modes]
(2, [(24.08, 0.1322)])
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...errors import VbcsError

__all__ = ["frf", "subspace", "response", "select_order", "modes", "Fit"]

REL_FLOOR = 1e-3  # the finest relative precision (rms) a model is asked for: 0.1 % of the response


def frf(ex, y, u):
    """(f, G, noise, x): G (lines, outputs, inputs) from the outputs ``y`` (steps, r) and the inputs
    ``u`` (steps, m) actually sent (deviations from their start), block by block (module doc);
    ``x`` (lines,) the input's line amplitude (the DFT of the multisine over one block's
    measured periods: U_b = x T[:, b])."""
    N, P, k = ex.period_steps, ex.periods, ex.k
    nb, m = ex.blocks, u.shape[1]
    Ys, Us, var = [], [], []
    for b in range(nb):
        s = ex.measured(b)
        yb = np.fft.rfft(y[s].reshape(P, N, -1), axis=1)[:, k]  # (P, lines, r)
        ub = np.fft.rfft(u[s].reshape(P, N, -1), axis=1)[:, k]
        Ys.append(yb.mean(axis=0))
        Us.append(ub.mean(axis=0))
        var.append(np.broadcast_to(_noise(y[s], P, k), yb.shape[1:]))
    Y = np.stack(Ys, axis=-1)  # (lines, r, nb)
    U = np.stack(Us, axis=-1)  # (lines, m, nb)
    Ui = np.linalg.pinv(U)  # (lines, nb, m): the inverse when m = nb (U has full row rank)
    G = Y @ Ui
    noise = np.stack(var, axis=-1) @ (np.abs(Ui) ** 2)  # (lines, r, m)
    x = np.einsum("lab,ab->l", U, ex.signs) / (m * nb)
    return ex.lines, G, noise, x


def _noise(y, P, k) -> np.ndarray:
    """Per channel, the noise variance of a line of the period average (r,), from the bins of the whole
    record's DFT that the multisine does not excite (those between its lines, P > 1): for white noise
    of variance s^2 every bin has E|Y_j|^2 = P N s^2 and the average of P periods' DFTs N s^2 / P,
    so var = E|Y_j|^2 / P^2 (the median over the bins / ln 2: a few bins near a ringing mode do not
    count). 0 when P = 1 (no such bins: unknown)."""
    if P < 2:
        return np.zeros(y.shape[1])
    Yf = np.fft.rfft(y, axis=0)
    j = np.arange(P * k[0], P * k[-1] + 1)
    j = j[j % P != 0]
    return np.median(np.abs(Yf[j]) ** 2, axis=0) / np.log(2.0) / P**2


def _basis(z, q):
    return z[None, :] ** np.arange(q)[:, None]  # (q, lines)


def _transient(z, x):
    """The transient's weight at each line, z / x: over the measured periods of a block (N steps
    on DFT lines, z^N = 1) the state equation reads z X = A X + B U + z (x_start - x_end), so in
    G = Y U^-1 the blocks' start and end states act as one more input of value z / x per input."""
    return z / x


def subspace_basis(f, G, x, dt, q):
    """The left singular vectors and values of the projected data (module doc, step 2)."""
    L, r, m = G.shape
    z = np.exp(2j * np.pi * np.asarray(f) * dt)
    W = _basis(z, q)  # (q, L)
    In = np.concatenate([np.broadcast_to(np.eye(m), (L, m, m)), _transient(z, x)[:, None, None] * np.eye(m)[None]],
                        axis=1)  # (L, 2m, m): inputs 1 and the transient's
    Gb = np.einsum("ql,lrm->qrlm", W, G).reshape(q * r, L * m)
    Ub = np.einsum("ql,lim->qilm", W, In).reshape(q * 2 * m, L * m)
    Gr, Ur = np.hstack([Gb.real, Gb.imag]), np.hstack([Ub.real, Ub.imag])
    R = np.linalg.qr(np.vstack([Ur, Gr]).T, mode="r")
    R22 = R[q * 2 * m:, q * 2 * m:].T
    Us, s, _ = np.linalg.svd(R22, full_matrices=False)
    return Us, s, z


def _bd(z, x, G, A, C):
    """B, D and the transient Xi minimising sum_l ||G_l - D - C (z_l I - A)^-1 (B + (z_l / x_l) Xi)||^2."""
    L, r, m = G.shape
    n = A.shape[0]
    X = np.linalg.solve(z[:, None, None] * np.eye(n)[None] - A[None], np.broadcast_to(np.eye(n), (L, n, n)))
    CX = C[None] @ X
    Phi = np.concatenate([CX, np.broadcast_to(np.eye(r), (L, r, r)), _transient(z, x)[:, None, None] * CX], axis=2)
    Phi = Phi.reshape(L * r, 2 * n + r)
    rhs = G.reshape(L * r, m)
    theta = np.linalg.lstsq(np.vstack([Phi.real, Phi.imag]), np.vstack([rhs.real, rhs.imag]), rcond=None)[0]
    fitted = (Phi @ theta).reshape(L, r, m)
    return theta[:n], theta[n:n + r], fitted


def subspace(f, G, x, dt, n, q=None, basis=None):
    """(A, B, C, D, fitted G) of order n fitted to G (lines, r, m) at f (Hz), ``x`` the line amplitudes."""
    L, r, m = G.shape
    q = q or n + 1
    Us, _, z = basis if basis is not None else subspace_basis(f, G, x, dt, q)
    Gam = Us[:, :n]
    A = np.linalg.lstsq(Gam[:-r], Gam[r:], rcond=None)[0]
    C = Gam[:r]
    B, D, fitted = _bd(z, x, G, A, C)
    return A, B, C, D, fitted


def response(A, B, C, D, f, dt) -> np.ndarray:
    """G (lines, r, m) = D + C (z I - A)^-1 B at f (Hz), z = e^(i 2 pi f dt)."""
    z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f, dtype=float)) * dt)
    n = A.shape[0]
    X = np.linalg.solve(z[:, None, None] * np.eye(n)[None] - A[None], np.broadcast_to(B, (z.size,) + B.shape))
    return D[None] + C[None] @ X


def modes(A, dt) -> list:
    """The continuous modes of A (module doc): complex pairs once (positive frequency), then real
    poles; each {hz, damping, growth_per_s} (a real pole: hz 0, damping 1 (or -1 if unstable))."""
    mu = np.linalg.eigvals(A)
    out = []
    for m in mu:
        if abs(m) < 1e-12:
            continue  # a pure delay state: z = 0
        lam = np.log(m.astype(complex)) / dt
        if lam.imag < -1e-9:
            continue
        w = abs(lam)
        out.append({"hz": float(w / (2 * np.pi)) if abs(lam.imag) > 1e-9 else 0.0,
                    "damping": float(-lam.real / w) if w > 0 else 1.0, "growth_per_s": float(lam.real),
                    "pole_rad_s": [float(lam.real), float(lam.imag)]})
    return sorted(out, key=lambda d: (d["hz"] == 0.0, d["hz"], -d["growth_per_s"]))


@dataclass
class Fit:
    order: int
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    scores: list = field(default_factory=list)  # [(n, V_n, AIC)]
    modes: list = field(default_factory=list)
    nrmse: float = 0.0  # sqrt(sum |G - G_n|^2 / sum |G|^2), G_n the model with the transient
    fitted: np.ndarray = None  # G_n (lines, r, m): the model with the fitted transient at the lines


def select_order(f, G, dt, n_max=40, noise=None, scale=None, x=None) -> Fit:
    """The order by Akaike's criterion (module doc), fitted to G (lines, r, m) at f (Hz); ``x``
    (lines,) the input's line amplitudes (default 1: the transient then is one more term of the
    form z Xi). ``scale`` (r,): output scales (the fit is done on G / scale, so every channel
    counts); the returned model is in the original units."""
    f = np.asarray(f, dtype=float)
    L, r, m = G.shape
    if not np.all(np.isfinite(G)):
        raise VbcsError("identification: the measured frequency response is not finite")
    x = np.ones(L, dtype=complex) if x is None else np.asarray(x, dtype=complex)
    scale = np.ones(r) if scale is None else np.asarray(scale, dtype=float)
    Gs = G / scale[None, :, None]
    n_max = int(min(n_max, max(1, (2 * L * m - r * m) // (2 * m + r + 1) - 1)))
    q = n_max + max(2, n_max // 4)
    basis = subspace_basis(f, Gs, x, dt, q)
    N = 2 * L * r * m
    total = float(np.sum(np.abs(Gs) ** 2))
    floor = (REL_FLOOR ** 2) * total / N
    if noise is not None:
        floor = max(floor, float(np.mean(noise / scale[None, :, None] ** 2)))
    best, scores = None, []
    for n in range(1, n_max + 1):
        A, B, C, D, fitted = subspace(f, Gs, x, dt, n, q, basis)
        e = float(np.sum(np.abs(fitted - Gs) ** 2))
        V = max(e / N, floor)
        aic = N * np.log(V) + 2 * (n * (n + 2 * m + r) + m * r)
        scores.append((n, e / N, float(aic)))
        if best is None or aic < best[0]:
            best = (aic, n, A, B, C, D, e, fitted)
    _, n, A, B, C, D, e, fitted = best
    C, D = C * scale[:, None], D * scale[:, None]
    return Fit(n, A, B, C, D, scores, modes(A, dt), float(np.sqrt(e / total)), fitted * scale[None, :, None])
