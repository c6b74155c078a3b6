"""Road/track roughness profiles r(x) (m, positive up) and their slopes dr/dx (m/m).

Harmonic superposition (paper Eqs. 8-12)::

    r(x) = sum_k a_k sin(2 pi n_k x + phi_k),   a_k = sqrt(2 G(n_k) dn),
    n_k = n_l + (k - 1/2) dn,   dn = (n_u - n_l) / N,   k = 1..N,
    G(n) = G(n0) (n / n0)^-w    (one-sided displacement PSD, m^3; n in cycles/m)

with defaults n0 = 0.1 cycles/m, w = 2, n_l = 0.01 cycles/m (100 m wavelength),
n_u = 2.83 cycles/m (0.35 m wavelength), N = 1024 bands, phases uniform in
[0, 2 pi) from ``np.random.default_rng(seed)``. The variance is
sum(a_k^2)/2 ~= integral of G over [n_l, n_u] = G(n0) n0^2 (1/n_l - 1/n_u) for w = 2
(1.59e-5 m^2, i.e. an RMS of 4.0 mm, for ISO class A with the defaults).

Evaluation speed. The simulation evaluates r and dr/dx at ~100 wheel positions
once per time step. A direct ``np.sin(np.outer(x, 2 pi n) + phi) @ a`` needs
N sines per position: 1.4-2.0 ms for 80 positions x 1024 bands on the 2-core
development machine (numpy 2.4, ~17-20 ns per float64 sine). Because generated
wavenumbers are equally spaced, 2 pi n_k = om_1 + j dom with j = Q p + q, so

    sum_k c_k e^{i 2 pi n_k x} = e^{i om_1 x} sum_{p,q} C[p, q] A[x, p] B[x, q],
    A[x, p] = e^{i dom Q p x},   B[x, q] = e^{i dom q x},   c_k = a_k e^{i phi_k},

one complex matrix product ``A @ C`` (P x Q = 32 x 32 for 1024 bands) plus a
row-wise dot with B; A and B are built from two complex exponentials per
position by repeated doubling of powers. r and dr/dx together take 73-93 us
for 80 positions x 1024 bands (timeit, 3000 calls x 5 repeats on that machine,
target < 150 us; ~20x faster than the direct form, agreeing with it to ~3e-13
relative at x ~ 1 km). One position takes ~24 us, 200 positions ~115 us.
Profiles built from non-uniform wavenumbers fall back to the direct form.
"""

import csv
import math
import re

from pathlib import Path

import numpy as np

from vbcs_mb.errors import ScenarioError

#: ISO 8608 road classes: G(n0) in m^3 at n0 = 0.1 cycles/m (geometric class mean).
#: A = 16e-6, B = 64e-6, ... each class 4x the previous, H = 4**7 * 16e-6 = 0.262144.
#: "paper" = 1.0e-5 m^3, the value of the paper's Case 1.
ISO_CLASSES = {letter: 16e-6 * 4.0**i for i, letter in enumerate("ABCDEFGH")}
ISO_CLASSES["paper"] = 1.0e-5

_CHUNK = 4096  # positions per block in HarmonicProfile, bounds temporary arrays to ~2 MB


def psd(n, Gd0, n0=0.1, w=2.0):
    """One-sided displacement PSD G(n) = Gd0 (n / n0)^-w in m^3.

    n: spatial frequency, cycles/m (> 0); Gd0: G(n0) in m^3 (e.g. 16e-6 for ISO A);
    n0: reference frequency, 0.1 cycles/m; w: waviness exponent, 2.
    """
    return Gd0 * (np.asarray(n, dtype=float) / n0) ** (-w)


def band_frequencies(n_lower, n_upper, bands):
    """Band centres n_k = n_l + (k - 1/2) dn, k = 1..N, and band width dn = (n_u - n_l)/N.

    Frequencies in cycles/m, e.g. (0.01, 2.83, 1024) -> dn = 0.00275390625.
    Raises ValueError unless 0 < n_lower < n_upper and bands is a positive integer.
    """
    if not 0 < n_lower < n_upper:
        raise ValueError(f"need 0 < n_lower < n_upper, got {n_lower} and {n_upper} cycles/m")
    if int(bands) != bands or bands < 1:
        raise ValueError(f"bands must be a positive integer, got {bands}")
    dn = (n_upper - n_lower) / int(bands)
    return n_lower + (np.arange(int(bands)) + 0.5) * dn, dn


class Profile:
    """A roughness profile along the track: r(x) in m and dr/dx in m/m at positions x in m.

    Every method accepts a scalar or an array of positions and returns arrays of its shape.
    """

    def __call__(self, x):
        """r(x) in m."""
        raise NotImplementedError

    def slope(self, x):
        """dr/dx in m/m (the convective rate is v * dr/dx in m/s)."""
        raise NotImplementedError

    def evaluate(self, x):
        """(r, dr/dx) in (m, m/m) at once; subclasses share work between the two."""
        return self(x), self.slope(x)

    def bound(self) -> float:
        """An upper bound on |r| (m) anywhere (the divergence guard's scale)."""
        raise NotImplementedError


class Smooth(Profile):
    """A perfectly smooth track: r = 0 and dr/dx = 0 everywhere (class "none")."""

    def __call__(self, x):
        return np.zeros(np.shape(x))

    def slope(self, x):
        return np.zeros(np.shape(x))

    def bound(self) -> float:
        return 0.0


class HarmonicProfile(Profile):
    """r(x) = sum_k a_k sin(2 pi n_k x + phi_k): amplitudes a_k (m), wavenumbers n_k
    (cycles/m), phases phi_k (rad), three 1-D arrays of equal length."""

    def __init__(self, amplitudes, wavenumbers, phases):
        a, n, phi = (np.array(v, dtype=float).ravel() for v in (amplitudes, wavenumbers, phases))
        if not a.size or not a.size == n.size == phi.size:
            raise ValueError("amplitudes, wavenumbers and phases need the same, non-zero length")
        self.amplitudes, self.wavenumbers, self.phases = a, n, phi
        for v in (a, n, phi):
            v.flags.writeable = False  # the precomputed sums below depend on them
        self._omega = 2 * math.pi * n  # rad/m
        c = a * np.exp(1j * phi)
        self._cd = np.stack([c, c * self._omega], axis=1)  # sums for r and for dr/dx
        self._factor()

    @classmethod
    def generate(cls, Gd0, seed, n_lower=0.01, n_upper=2.83, bands=1024, n0=0.1, w=2.0):
        """Random-phase profile with PSD G(n) = Gd0 (n/n0)^-w (Gd0 in m^3, n in cycles/m).

        Defaults: 1024 bands over 0.01..2.83 cycles/m, n0 = 0.1 cycles/m, w = 2.
        The same seed gives the identical profile (np.random.default_rng(seed)).
        """
        n, dn = band_frequencies(n_lower, n_upper, bands)
        phases = np.random.default_rng(seed).uniform(0.0, 2 * math.pi, n.size)
        return cls(np.sqrt(2 * psd(n, Gd0, n0, w) * dn), n, phases)

    def _factor(self):
        """Prepare the P x Q factored sum when the wavenumbers are equally spaced."""
        om, K = self._omega, self._omega.size
        self._dom = (om[-1] - om[0]) / (K - 1) if K > 1 else 0.0
        grid = om[0] + self._dom * np.arange(K)
        self._uniform = np.allclose(om, grid, rtol=0, atol=1e-12 * np.abs(om).max())
        self._Q = math.ceil(math.sqrt(K))
        self._P = math.ceil(K / self._Q)
        padded = np.zeros((self._P * self._Q, 2), dtype=complex)
        padded[:K] = self._cd
        self._C = padded.reshape(self._P, self._Q * 2)  # C[p, (q, s)]

    def _sums(self, x):
        """sum_k c_k e^{i w_k x} (column 0) and sum_k w_k c_k e^{i w_k x} (column 1)."""
        if not self._uniform:
            return np.exp(1j * np.multiply.outer(x, self._omega)) @ self._cd
        z = np.exp(1j * self._dom * x)
        B = _powers(z, self._Q)  # B[q, m] = e^{i dom q x_m}
        A = _powers(B[-1] * z, self._P)  # A[p, m] = e^{i dom Q p x_m}
        S = (A.T @ self._C).reshape(x.size, self._Q, 2)
        return np.exp(1j * self._omega[0] * x)[:, None] * (B.T[:, None, :] @ S)[:, 0, :]

    def evaluate(self, x):
        """(r in m, dr/dx in m/m) at positions x in m, evaluated in blocks of 4096."""
        x = np.asarray(x, dtype=float)
        flat = x.ravel()
        s = np.concatenate([self._sums(flat[i:i + _CHUNK]) for i in range(0, flat.size, _CHUNK)]
                           or [np.zeros((0, 2), complex)])
        return s[:, 0].imag.reshape(x.shape), s[:, 1].real.reshape(x.shape)

    def __call__(self, x):
        return self.evaluate(x)[0]

    def bound(self) -> float:
        """sum |a_k|: no superposition of the harmonics can exceed it."""
        return float(np.sum(np.abs(self.amplitudes)))

    def slope(self, x):
        return self.evaluate(x)[1]


class GeneratedProfile(Profile):
    """:meth:`HarmonicProfile.generate` made on first use, from checked parameters.

    A :class:`~vbcs_mb.setup.Setup` holds one of these, so building a set-up allocates
    nothing per band and :func:`vbcs_mb.estimate.check_resources` can look at ``bands``
    before 1e9 bands take 130 GB. Same arguments and results as ``generate``.
    """

    def __init__(self, Gd0, seed, n_lower=0.01, n_upper=2.83, bands=1024, n0=0.1, w=2.0):
        if not 0 < n_lower < n_upper:
            raise ValueError(f"need 0 < n_lower < n_upper, got {n_lower} and {n_upper} cycles/m")
        if int(bands) != bands or bands < 1:
            raise ValueError(f"bands must be a positive integer, got {bands}")
        self.args = (Gd0, seed, n_lower, n_upper, int(bands), n0, w)
        self.bands = int(bands)
        first = n_lower + 0.5 * (n_upper - n_lower) / self.bands
        with np.errstate(over="ignore"):
            top = math.sqrt(2 * float(psd(first, Gd0, n0, w)) * (n_upper - n_lower) / self.bands)
        if not math.isfinite(top):
            raise ValueError(f"the PSD G(n) = G(n0) (n / n0)^-w overflows at the lowest band (n = {first:g} "
                             f"cycles/m, n0 = {n0:g}, w = {w:g}); expected a finite roughness")
        self._made = None

    @property
    def made(self) -> HarmonicProfile:
        if self._made is None:
            self._made = HarmonicProfile.generate(*self.args)
        return self._made

    amplitudes = property(lambda self: self.made.amplitudes)
    wavenumbers = property(lambda self: self.made.wavenumbers)
    phases = property(lambda self: self.made.phases)

    def evaluate(self, x):
        return self.made.evaluate(x)

    def __call__(self, x):
        return self.made(x)

    def slope(self, x):
        return self.made.slope(x)

    def bound(self) -> float:
        """The generated profile's bound on |r| (m), for the divergence guard."""
        return self.made.bound()


def _powers(z, count):
    """Rows z**0 .. z**(count-1) of a vector z by repeated doubling (log2(count) products)."""
    out = np.empty((count, z.size), dtype=complex)
    out[0] = 1.0
    width, zk = 1, z
    while width < count:
        take = min(width, count - width)
        np.multiply(out[:take], zk, out=out[width:width + take])
        width, zk = width + take, zk * zk
    return out


class TabulatedProfile(Profile):
    """Measured profile: points x (m, strictly increasing) and r (m), linear in between.

    r = 0 outside [x[0], x[-1]]; the slope is the piecewise-constant segment slope
    (at an interior node the slope of the segment to its right), 0 outside the range.
    """

    def __init__(self, x, r):
        self.x, self.r = np.array(x, dtype=float).ravel(), np.array(r, dtype=float).ravel()
        if self.x.size < 2 or self.x.size != self.r.size:
            raise ValueError("x and r need the same length, at least 2")
        if np.any(np.diff(self.x) <= 0):
            raise ValueError("x must be strictly increasing")
        with np.errstate(over="ignore"):  # an absurd r (1e308) gives an infinite slope: the guard's to report
            self._segment_slope = np.diff(self.r) / np.diff(self.x)

    @classmethod
    def from_csv(cls, path):
        """Read a CSV file with header exactly ``x,r`` (metres), one point per line.

        Raises ScenarioError(path, "roughness.file", ...) when the file is missing or
        unreadable, the header differs, a cell is not a finite number, a line does not
        have 2 cells, there are fewer than 2 data rows, x is not strictly increasing, or
        some |r| exceeds :data:`MAX_R` (not a track irregularity: a profile in mm,
        or absolute levels).
        """
        def bad(message):
            return ScenarioError(path, "roughness.file", message)

        rows = csv_rows(path, bad)
        header = [c.strip() for c in rows[0][1]] if rows else []
        if header != ["x", "r"]:
            raise bad(f"header must be exactly 'x,r', got '{','.join(header)}'")
        points = np.array([_numbers(line, row, bad) for line, row in rows[1:]]).reshape(-1, 2)
        if len(points) < 2:
            raise bad(f"need at least 2 data rows, got {len(points)}")
        big = np.flatnonzero(np.abs(points[:, 1]) > MAX_R)
        if big.size:
            i = big[0]
            raise bad(f"line {rows[i + 1][0]}: r = {points[i, 1]:g} m; expected a roughness, |r| <= {MAX_R:g} m "
                      f"(a profile relative to the track's line)")
        drop = np.flatnonzero(np.diff(points[:, 0]) <= 0)
        if drop.size:
            i = drop[0]
            raise bad(f"x must be strictly increasing, but line {rows[i + 2][0]} has "
                      f"x = {points[i + 1, 0]:g} after x = {points[i, 0]:g}")
        return cls(points[:, 0], points[:, 1])

    def __call__(self, x):
        return np.interp(x, self.x, self.r, left=0.0, right=0.0)

    def bound(self) -> float:
        return float(np.max(np.abs(self.r)))

    def slope(self, x):
        x = np.asarray(x, dtype=float)
        i = np.clip(np.searchsorted(self.x, x, side="right") - 1, 0, self.x.size - 2)
        inside = (x >= self.x[0]) & (x <= self.x[-1])
        return np.where(inside, self._segment_slope[i], 0.0)


def csv_rows(path, bad) -> list:
    """[(line number, cells)] of a CSV file's non-blank lines (UTF-8, a byte-order mark allowed); a missing
    or unreadable file raises ``bad(message)`` (the caller's one-line error naming its key)."""
    try:
        size = Path(path).stat().st_size
        if size > MAX_BYTES:
            raise bad(f"{size / 1e6:.0f} MB: expected a profile of at most {MAX_BYTES / 1e6:.0f} MB (some 10 "
                      f"million points)")
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            return [(reader.line_num, row) for row in reader if any(c.strip() for c in row)]
    except FileNotFoundError:
        raise bad("file not found") from None
    except UnicodeDecodeError:
        raise bad("file is not UTF-8 text") from None
    except csv.Error as exc:  # a cell beyond the csv module's field limit (131072 characters), ...
        raise bad(f"line {reader.line_num}: not a CSV row of numbers ({exc})") from None
    except OSError as exc:
        raise bad(f"cannot read file: {exc.strerror}") from None


MAX_R = 1.0  # m: beyond any track or road irregularity; a profile is measured from the track's line
MAX_BYTES = 256e6  # a profile file read whole: 256 MB holds ~10 million points, 2 km at 0.2 mm


#: a number as a CSV cell holds one: ASCII digits, one optional sign, point and exponent (Python's float()
#: also takes "1_0" as 10, "١٠" as 10, "infinity" and "nan": none is a measurement)
NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", re.ASCII)


def _numbers(line, row, bad):
    """The two finite floats of one CSV data row, or ScenarioError via bad(message).

    >>> _numbers(3, [" 1.5", "-2e-3 "], ValueError)
    [1.5, -0.002]
    >>> _numbers(3, ["1_0", "0"], ValueError)
    Traceback (most recent call last):
    ...
    ValueError: line 3: cell '1_0' is not a finite number
    """
    if len(row) != 2:
        raise bad(f"line {line}: expected 2 cells 'x,r', got {len(row)}")
    values = []
    for cell in row:
        text = cell.strip()
        values.append(float(text) if NUMBER.fullmatch(text) else math.nan)
        if not math.isfinite(values[-1]):  # (shown escaped if not ASCII: a message stays one plain line)
            raise bad(f"line {line}: cell '{text if text.isascii() else ascii(text)[1:-1]}' is not a finite number")
    return values


def make_profile(kind, seed, file=None, n_lower=0.01, n_upper=2.83, bands=1024, n0=0.1,
                 w=2.0, scenario_file="<scenario>"):
    """The profile a scenario asks for.

    file (path to an ``x,r`` CSV, m) overrides kind; kind "none" -> Smooth; an ISO 8608
    letter "A".."H" (case-insensitive) or "paper" -> HarmonicProfile.generate (made on first use) with
    G(n0) from ISO_CLASSES, the given seed and band parameters (defaults 0.01..2.83
    cycles/m, 1024 bands, n0 = 0.1 cycles/m, w = 2). Unknown kinds and bad band
    parameters raise ScenarioError naming scenario_file.
    """
    if file:
        return TabulatedProfile.from_csv(file)
    name = str(kind).strip()
    name = name.lower() if name.lower() in ("none", "paper") else name.upper()
    if name == "none":
        return Smooth()
    if name not in ISO_CLASSES:
        raise ScenarioError(scenario_file, "roughness.class",
                            f"expected 'none', 'A'..'H' or 'paper', got '{kind}'")
    try:
        return GeneratedProfile(ISO_CLASSES[name], seed, n_lower, n_upper, bands, n0, w)
    except ValueError as exc:
        raise ScenarioError(scenario_file, "roughness", str(exc)) from None


def periodogram_psd(r, dx, segment=1500.0):
    """One-sided PSD estimate (n in cycles/m, G in m^3) of a profile r (m) sampled every dx m.

    scipy.signal.welch with a Hann window, segments of `segment` m (default 1500 m,
    capped at the record length; frequency resolution 1/segment = 6.7e-4 cycles/m,
    a quarter of the default band width 0.00275 cycles/m so single harmonics are
    resolved), 50 % overlap, mean removed per segment, density scaling. The n = 0 bin
    is dropped so that the result can go straight onto log axes. With K segments the
    relative standard deviation of each estimate is about 1/sqrt(K) (Gaussian data).
    """
    from scipy.signal import welch  # here, not at the top: scipy.signal takes ~0.7 s to import

    r = np.asarray(r, dtype=float)
    nperseg = min(r.size, max(8, int(round(segment / dx))))
    n, G = welch(r, fs=1.0 / dx, window="hann", nperseg=nperseg, noverlap=nperseg // 2,
                 detrend="constant", scaling="density")
    return n[1:], G[1:]
