"""The compiled blocks' arithmetic, reordered for speed, against the straightforward forms it replaced.

The central-difference kernel forms r = f - C v - K u over the nonzeros in compressed rows and
a = A^-1 r by the explicit inverse of the small diagonal blocks (``banded.sparse_step``), and the
contact kernel evaluates a contact's mode weights as per-element polynomials
(``geometry.mode_polynomials``), their slopes by the cubic's own derivative (``geometry.cubic_and_slope``). Neither is the old arithmetic's order, so the results differ in
the last bits: here each part is checked against its independent dense form, and whole runs
(Case 1, Case 2 and property draws of a train) against the un-optimised path the engine keeps,
``integrators.CentralDifference`` (banded products, the Cholesky solve) with the engine's force
function, to 1e-12 of every output channel's peak.
"""

import numpy as np
from conftest import defaults
from hypothesis import given, settings
from hypothesis import strategies as st

from vbcs_mb.bridge.geometry import hermite
from vbcs_mb.bridge.spec import BridgeSpec
from vbcs_mb.engines import banded as bd
from vbcs_mb.engines import jit, make_engine
from vbcs_mb.bridge.geometry import element_at
from vbcs_mb.bridge.geometry import cubic_and_slope, mode_polynomials
from vbcs_mb.engines.coupling import _element_at
from vbcs_mb.roughness import make_profile
from vbcs_mb.scenario.loader import load
from vbcs_mb.setup import Setup

TOL = 1e-12  # of each channel's peak


def _spd_blocks(sizes, bandwidth, rng):
    """A block-diagonal SPD matrix, each block banded (``bandwidth``), and M, C of the same pattern."""
    n = sum(sizes)
    K, M, C = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
    s = 0
    for b in sizes:
        r = slice(s, s + b)
        for A, scale in ((K, 1e6), (M, 1e3), (C, 1e2)):
            X = rng.standard_normal((b, b)) * np.tri(b, b, 0) * (np.subtract.outer(range(b), range(b)) <= bandwidth)
            A[r, r] = scale * (X @ X.T + b * np.eye(b))
        s += b
    kd = bandwidth
    return [bd.band(A, kd) for A in (M, C, K)], (M, C, K)


@settings(max_examples=25, deadline=None)
@given(sizes=st.lists(st.integers(1, 12), min_size=1, max_size=6), long=st.integers(0, 60),
       bandwidth=st.integers(0, 3), seed=st.integers(0, 2**31 - 1))
def test_the_compressed_rows_give_the_residual_and_the_solve_of_the_dense_matrices(sizes, long, bandwidth, seed):
    # a long banded block (its inverse dense) is solved by the factor; the small ones by their inverse
    rng = np.random.default_rng(seed)
    sizes = sizes + ([long] if long else [])
    (Mb, Cb, Kb), (M, C, K) = _spd_blocks(sizes, bandwidth, rng)
    dt = 1e-3
    A = M + 0.5 * dt * C
    L = bd.factor(bd.combine((1.0, Mb), (0.5 * dt, Cb)))
    SPI, SPX, Lr = bd.sparse_step(Mb, Cb, Kb, L, dt)
    n = A.shape[0]
    f, v, u = (rng.standard_normal(n) * s for s in (1e3, 1.0, 1e-3))
    r = f.copy()
    jit.python(bd._sparse_residual)(SPI, SPX, v, u, r)
    exact = f - C @ v - K @ u
    assert np.max(np.abs(r - exact)) <= 1e-13 * (np.abs(f) + np.abs(C) @ np.abs(v) + np.abs(K) @ np.abs(u)).max()
    a = np.empty(n)
    jit.python(bd._sparse_solve)(SPI, SPX, Lr.ab, Lr.lo, Lr.hi, r, a)
    assert np.allclose(a, np.linalg.solve(A, r), rtol=1e-11, atol=1e-13 * np.abs(np.linalg.solve(A, r)).max())
    groups = SPI[SPI[3]: SPI[3] + 5 * SPI[2]].reshape(-1, 5).astype(np.int64)  # the inverse's row groups
    inverted = np.zeros(n, bool)
    for i, g, _, m, _ in groups:
        assert g in (1, 2, 4) and m > 0
        inverted[i:i + g] = True
    assert SPI[0] == (not inverted.all())  # the factor's solve runs only where it has rows
    if bandwidth > 0 and long > 3 * (bandwidth + 1):  # its inverse has more than 3x its factor's entries: left to the factor
        assert not inverted[-long:].any()
    assert inverted[: n - long].all() or bandwidth > 0  # a diagonal block is always inverted


@settings(max_examples=40, deadline=None)
@given(xi=st.floats(0.0, 1.0), h=st.floats(0.05, 5.0),
       pe=st.lists(st.floats(-1e3, 1e3), min_size=4, max_size=4))
def test_mode_polynomials_are_the_hermite_weights(xi, h, pe):
    c = mode_polynomials(np.array(pe), h)
    N, Nx = hermite(np.array([xi]), h)
    p = ((c[3] * xi + c[2]) * xi + c[1]) * xi + c[0]
    scale = np.abs(pe) @ np.array([1.0, h, 1.0, h]) + 1e-300
    assert c.shape == (4,)
    assert abs(p - N[0] @ pe) <= 1e-14 * scale
    p2, dp = cubic_and_slope(*c, xi)  # the contact kernel's form: the slope from the cubic's own coefficients
    assert abs(p2 - N[0] @ pe) <= 1e-14 * scale
    assert abs(dp / h - Nx[0] @ pe) <= 1e-13 * scale / h


@settings(max_examples=60, deadline=None)
@given(x=st.floats(-30.0, 160.0), spans=st.integers(1, 5), L=st.floats(5.0, 40.0), gap=st.sampled_from([0.0, 0.01, 0.5]),
       ne=st.integers(1, 60), on_node=st.booleans())
def test_the_element_lookup_by_reciprocals_is_the_division_form_up_to_rounding(x, spans, L, gap, ne, on_node):
    # the same track point: the same element and xi, or at an element's end xi = 1 of one and 0 of the next
    pitch, h = L + gap, L / ne
    if on_node:  # exactly at a node, where a rounding may pick either element
        x = (int(abs(x)) % spans) * pitch + (int(abs(x) * 7) % (ne + 1)) * h
    on, e, xi = element_at(x, pitch, L, ne, spans, h)
    on2, e2, xi2 = jit.python(_element_at)(x, 1.0 / pitch, pitch, L, ne, spans, 1.0 / h)
    if on and on2:
        g, g2 = e + xi, e2 + xi2  # the position in elements, continuous across an element's end
        assert abs(g - g2) <= 1e-12 * (abs(g) + 1.0), (e, xi, e2, xi2)
    else:  # off the spans in one: at most at a span's end, where the weights vanish
        assert on == on2 or min(abs(x - j * pitch - d) for j in range(spans + 1) for d in (0.0, L)) <= 1e-12 * (abs(x) + 1)


def _compare(setup):
    """Rows of the compiled blocks against the un-optimised Python integrator, per channel relative to its peak."""
    fast = make_engine("handcoded", setup)
    slow = make_engine("handcoded", setup)
    slow._method = None  # integrators.CentralDifference: banded products, the Cholesky solve
    n = setup.n_steps
    rows = [np.empty((n, 1 + len(fast.channel_names))) for _ in range(2)]
    fast.advance(n, rows[0])
    slow.advance(n, rows[1])
    peak = np.max(np.abs(rows[1]), axis=0)
    err = np.max(np.abs(rows[0] - rows[1]), axis=0) / np.where(peak > 0, peak, 1.0)
    return dict(zip(["t"] + list(fast.channel_names), err)), fast


def test_case1_case2_braking_and_two_axle_within_1e12_of_the_unoptimised_path():
    engines = {}
    for case in ("case1", "case2", "braking", "two_axle"):
        err, e = _compare(load(f"scenarios/{case}.toml").to_setup())
        worst = max(err, key=err.get)
        assert err[worst] <= TOL, (case, worst, err[worst])
        assert err[worst] > 0.0 or case in ("braking", "two_axle")  # reordered: not the old bits
        engines[case] = e
    e = engines["case2"]
    blocks = bd.diagonal_blocks(e.system.M, e.system.C, e.system.K)  # Case 2's: the modes, then the cars
    assert blocks[:e.nb] == [(m, 1) for m in range(e.nb)]  # a modal bridge: one mode a block
    assert [b for _, b in blocks[e.nb:]] == [10, 10, 34]  # two cars, then three joined by their couplers' x


@settings(max_examples=3, deadline=None)
@given(cars=st.integers(1, 3), kmh=st.floats(80.0, 200.0), seed=st.integers(0, 1000))
def test_train_draws_within_1e12_of_the_unoptimised_path(cars, kmh, seed):
    p, build = defaults("train")
    p["cars"] = cars
    v = build(p)
    b = BridgeSpec(2, 25.0, 2303.0, 8.323e9, damping_ratio=0.02, elements_per_span=20)
    s = Setup(v, b, kmh / 3.6, 1e-3, 0.6, make_profile("A", seed=seed),
              {"handcoded": {"integrator": "central_difference", "modal_cutoff_hz": "auto"}})
    err, _ = _compare(s)
    worst = max(err, key=err.get)
    assert err[worst] <= TOL, (worst, err[worst])


@settings(max_examples=25, deadline=None)
@given(shape=st.tuples(st.integers(1, 6), st.integers(1, 20)), density=st.floats(0.0, 1.0), seed=st.integers(0, 2**31 - 1))
def test_fill_rows_midspans_are_the_dense_operators_products_to_the_bit(shape, density, seed):
    # the midspan channels from the operator's nonzeros: the dense row sums in the same order, zeros left out
    from vbcs_mb.engines.stepping import fill_row

    rng = np.random.default_rng(seed)
    A = rng.standard_normal(shape) * (rng.random(shape) < density)
    u, v, a = (rng.standard_normal(shape[1]) for _ in range(3))
    row = np.empty(3 * shape[0])
    none = np.zeros(0, np.int64)
    jit.python(fill_row)(row, bd.compressed_rows(A), u, v, a, none, np.zeros(0), none, 0.0, np.zeros(0), np.zeros(0))
    for j in range(shape[0]):
        for k, x in enumerate((u, v, a)):
            s = 0.0
            for i in range(shape[1]):
                s += A[j, i] * x[i]
            assert row[3 * j + k] == s


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 30), density=st.floats(0.0, 1.0), seed=st.integers(0, 2**31 - 1))
def test_row_groups_cover_each_row_once_within_their_fill(n, density, seed):
    rng = np.random.default_rng(seed)
    A = (rng.random((n, n)) < density) * 1.0
    rows = sorted(rng.choice(n, size=rng.integers(1, n + 1), replace=False).tolist())
    groups = bd._groups((A,), rows)
    covered = [i + r for i, g in groups for r in range(g)]
    assert covered == rows and all(g in (1, 2, 4) for _, g in groups)
    for i, g in groups:
        if g > 1:
            padded = g * np.count_nonzero(A[i:i + g].any(axis=0))
            assert padded <= 2.0 * np.count_nonzero(A[i:i + g]) + 8
