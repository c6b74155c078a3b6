"""Error metrics between hybrid-test and reference time histories.

Comparison metrics (paper, Eqs. 16-18), all returned as fractions, not percent:

* PVE  = |A - A0| / A0, with A = max|x| and A0 = max|x_ref| (peak value error);
* RMSD = sqrt(sum (x - x_ref)^2 / sum x_ref^2) (normalised RMS deviation);
* CC   = sum x y / sqrt(sum x^2 sum y^2) (correlation coefficient, no mean removed).

Tracking criteria of the RTHS benchmark (Silva et al. 2020), measured x_m
against target (commanded/desired) x_t:

* J1 = time lag of x_m behind x_t that maximises their cross-correlation,
  searched within +-max_lag and refined by parabolic interpolation
  (reported in milliseconds, positive when x_m lags);
* J2 = 100 std(x_m - x_t) / std(x_t)   (percent);
* J3 = 100 max|x_m - x_t| / max|x_t|   (percent).

Performance criteria of the same benchmark, a substructured result x against the fully
numerical reference x_ref (the benchmark's evaluation script, F4_evaluation.m, defines
J4-J9 for its three-storey frame; the floors map onto our channels as below):

* J4 = 100 std(x_m - x_ref) / std(x_ref): the experimental (measured) displacement against
  the reference's at the coupling point (benchmark: first floor);
* J5 = 100 max|x_m - x_ref| / max|x_ref|: the same, peak;
* J6, J7 = 100 std(x - x_ref) / std(x_ref) and J8, J9 = 100 max|x - x_ref| / max|x_ref|:
  the numerical substructure's responses (benchmark: second and third floors; ours:
  each span's midspan displacement).

:func:`nrms_error` and :func:`peak_error` are the two forms (J2, J4, J6, J7 and J3, J5,
J8, J9); :func:`criteria` gathers J1-J5 for one actuator and the numerical ones per
channel. Over perturbed plants the benchmark reports each criterion's spread
(:mod:`vbcs_mb.studies.perturb`).

Signals are 1-D arrays of equal length in any consistent unit; every metric
is dimensionless except J1. Bad input (different lengths, NaN/inf, an
identically zero reference) raises :class:`MetricError`, which is a
``ValueError`` and a :class:`vbcs_mb.errors.VbcsError`.
"""

import numpy as np

from vbcs_mb.errors import MetricError

__all__ = ["MetricError", "pve", "rmsd", "cc", "compare", "tracking", "nrms_error", "peak_error", "criteria",
           "compare_tables"]


# ---------------------------------------------------------------- validation

def _signal(a, name):
    """Return `a` as a finite, non-empty 1-D float array, or raise MetricError."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 1:
        raise MetricError(f"{name} must be 1-D, got shape {a.shape}")
    if a.size == 0:
        raise MetricError(f"{name} is empty")
    bad = ~np.isfinite(a)
    if bad.any():
        i = int(np.argmax(bad))
        kind = "NaN" if np.isnan(a[i]) else "inf"
        raise MetricError(f"{name} contains {kind} at sample {i}")
    return a


def _pair(a, b, name_a, name_b):
    """Validate two signals and check they have the same number of samples."""
    a, b = _signal(a, name_a), _signal(b, name_b)
    if a.size != b.size:
        raise MetricError(f"{name_a} has {a.size} samples, {name_b} has {b.size}")
    return a, b


def _nonzero(a, name, what):
    if not np.any(a):
        raise MetricError(f"{name} is identically zero: {what} undefined")


# ---------------------------------------------------------------- comparison

def _pve(x, x_ref):
    a0 = np.max(np.abs(x_ref))
    return float(abs(np.max(np.abs(x)) - a0) / a0)


def _rmsd(x, x_ref):
    return float(np.sqrt(np.sum((x - x_ref) ** 2) / np.sum(x_ref ** 2)))


def _cc(x, y):
    return float(np.sum(x * y) / np.sqrt(np.sum(x ** 2) * np.sum(y ** 2)))


def pve(x, x_ref) -> float:
    """Peak value error |max|x| - max|x_ref|| / max|x_ref| (fraction).

    >>> pve([0.0, -1.5, 0.5], [0.0, 1.0, -0.5])   # |1.5 - 1.0| / 1.0
    0.5
    """
    x, x_ref = _pair(x, x_ref, "x", "x_ref")
    _nonzero(x_ref, "x_ref", "PVE is")
    return _pve(x, x_ref)


def rmsd(x, x_ref) -> float:
    """Normalised RMS deviation sqrt(sum (x - x_ref)^2 / sum x_ref^2) (fraction).

    >>> rmsd([3.0, 4.0], [3.0, 0.0])   # sqrt((0 + 16) / 9)
    1.3333333333333333
    """
    x, x_ref = _pair(x, x_ref, "x", "x_ref")
    _nonzero(x_ref, "x_ref", "RMSD is")
    return _rmsd(x, x_ref)


def cc(x, y) -> float:
    """Correlation coefficient sum x y / sqrt(sum x^2 sum y^2), in [-1, 1].

    >>> cc([1.0, 0.0], [1.0, 1.0])   # 1 / sqrt(1 * 2)
    0.7071067811865475
    """
    x, y = _pair(x, y, "x", "y")
    _nonzero(x, "x", "CC is")
    _nonzero(y, "y", "CC is")
    return _cc(x, y)


def compare(x, x_ref) -> dict:
    """PVE, RMSD and CC of a test signal against its reference (fractions).

    >>> compare([0.0, 2.0], [0.0, 1.0])
    {'pve': 1.0, 'rmsd': 1.0, 'cc': 1.0}
    """
    x, x_ref = _pair(x, x_ref, "x", "x_ref")
    _nonzero(x_ref, "x_ref", "PVE and RMSD are")
    _nonzero(x, "x", "CC is")
    return {"pve": _pve(x, x_ref), "rmsd": _rmsd(x, x_ref), "cc": _cc(x, x_ref)}


# ------------------------------------------------------------------ tracking

def _lag_samples(x_m, x_t, k_min, k_max, refine=True):
    """Lag (samples, > 0 when x_m lags x_t) in [k_min, k_max] maximising the correlation.

    The correlation at integer lag k is the correlation coefficient of the
    overlapping parts, x_m[n] against x_t[n - k], of the mean-removed signals;
    normalising by the overlap energy removes the bias of the raw sum towards
    zero lag. All lags come from one zero-padded FFT, so the cost is O(N log N).
    With ``refine`` the peak is refined by parabolic interpolation (fractional
    samples), else the integer lag is returned. A peak at either end of the
    window raises: the lag may lie outside it.
    """
    n = x_m.size
    a, b = x_m - x_m.mean(), x_t - x_t.mean()
    size = 1 << int(np.ceil(np.log2(n + max(abs(k_min), abs(k_max)))))  # no wrap-around inside the window
    r = np.fft.irfft(np.fft.rfft(a, size) * np.conj(np.fft.rfft(b, size)), size)
    k = np.arange(k_min, k_max + 1)
    raw = r[k % size]  # raw[k] = sum_n a[n] b[n - k]
    # overlap energies: for k >= 0, a[k:] with b[:n-k]; for k < 0, a[:n+k] with b[-k:]
    ca = np.concatenate(([0.0], np.cumsum(a * a)))
    cb = np.concatenate(([0.0], np.cumsum(b * b)))
    kp = np.maximum(k, 0)
    km = np.maximum(-k, 0)
    ea = ca[n - km] - ca[kp]
    eb = cb[n - kp] - cb[km]
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where((ea > 0) & (eb > 0), raw / np.sqrt(ea * eb), -np.inf)
    i = int(np.argmax(rho))
    if i == 0 or i == k.size - 1:
        raise MetricError(
            f"cross-correlation peaks at the edge of the {k_min}..{k_max}-sample lag window: "
            "the lag may lie outside it; increase max_lag"
        )
    if not refine:
        return float(k[i])
    y0, y1, y2 = rho[i - 1], rho[i], rho[i + 1]
    curv = y0 - 2.0 * y1 + y2
    delta = 0.5 * (y0 - y2) / curv if curv < 0 else 0.0
    return k[i] + delta


def tracking(x_meas, x_target, dt, max_lag=0.05, min_lag=None, refine=True) -> dict:
    """Tracking criteria J1 (ms), J2 (%) and J3 (%) of measured against target.

    ``dt`` is the sampling interval in seconds; J1's lag is searched from
    ``min_lag`` (default -max_lag) to ``max_lag`` seconds (default 0.05 s),
    refined between samples by a parabola unless ``refine`` is False. The
    benchmark's F4_evaluation.m searches the integer lags 0..49 samples
    (``max_lag=49 * dt, min_lag=0.0, refine=False``: at 4096 Hz a lag above
    12 ms cannot be measured there).

    >>> t = np.arange(2000) * 1e-3                     # 2 s at 1 kHz
    >>> x_t = np.sin(2 * np.pi * 2 * t)
    >>> x_m = 1.1 * np.sin(2 * np.pi * 2 * (t - 0.003))   # 10 % larger, 3 ms late
    >>> {k: round(v, 2) for k, v in tracking(x_m, x_t, 1e-3).items()}
    {'J1_ms': 3.0, 'J2': 10.75, 'J3': 10.75}

    (error amplitude |1.1 exp(-i 2 pi 2 0.003) - 1| = 0.1075 of the target's.)
    """
    x_m, x_t = _pair(x_meas, x_target, "x_meas", "x_target")
    if not (np.isfinite(dt) and dt > 0):
        raise MetricError(f"dt must be a positive number of seconds, got {dt!r}")
    if not (np.isfinite(max_lag) and max_lag > 0):
        raise MetricError(f"max_lag must be a positive number of seconds, got {max_lag!r}")
    k_max = int(np.floor(max_lag / dt + 1e-9))
    if k_max < 1:
        raise MetricError(f"max_lag = {max_lag} s is shorter than one sample (dt = {dt} s)")
    if k_max > x_m.size - 2:
        raise MetricError(
            f"max_lag = {max_lag} s is {k_max} samples, too long for {x_m.size}-sample signals"
        )
    if min_lag is not None and not (np.isfinite(min_lag) and min_lag < max_lag):
        raise MetricError(f"min_lag must be a number of seconds below max_lag = {max_lag}, got {min_lag!r}")
    k_min = -k_max if min_lag is None else int(np.ceil(min_lag / dt - 1e-9))
    if k_max - k_min < 2:
        raise MetricError(f"the lag window {min_lag} .. {max_lag} s holds fewer than 3 lags at dt = {dt} s")
    _nonzero(x_t, "x_target", "J3 is")
    if np.ptp(x_t) == 0:
        raise MetricError("x_target is constant: J1 and J2 are undefined")
    if np.ptp(x_m) == 0:
        raise MetricError("x_meas is constant: J1 is undefined")
    return {
        "J1_ms": float(_lag_samples(x_m, x_t, k_min, k_max, refine) * dt * 1e3),
        "J2": _nrms(x_m, x_t),
        "J3": _peak(x_m, x_t),
    }


# --------------------------------------------------------------- performance

def _nrms(x, x_ref):
    return float(100.0 * np.std(x - x_ref) / np.std(x_ref))


def _peak(x, x_ref):
    return float(100.0 * np.max(np.abs(x - x_ref)) / np.max(np.abs(x_ref)))


def nrms_error(x, x_ref) -> float:
    """100 std(x - x_ref) / std(x_ref) (percent): the benchmark's J2, J4, J6, J7.

    The standard deviation removes the mean, so a constant offset costs nothing:

    >>> nrms_error([1.0, 3.0, 1.0, 3.0], [0.0, 2.0, 0.0, 2.0])
    0.0
    >>> nrms_error([0.0, 3.0, 0.0, 3.0], [0.0, 2.0, 0.0, 2.0])   # std 1.5 - 1 over std 1
    50.0
    """
    x, x_ref = _pair(x, x_ref, "x", "x_ref")
    if np.ptp(x_ref) == 0:
        raise MetricError("x_ref is constant: the normalised RMS error is undefined")
    return _nrms(x, x_ref)


def peak_error(x, x_ref) -> float:
    """100 max|x - x_ref| / max|x_ref| (percent): the benchmark's J3, J5, J8, J9.

    >>> peak_error([0.0, 1.5, -1.0], [0.0, 2.0, -1.0])
    25.0
    """
    x, x_ref = _pair(x, x_ref, "x", "x_ref")
    _nonzero(x_ref, "x_ref", "the peak error is")
    return _peak(x, x_ref)


def criteria(x_meas, x_target, dt, x_ref=None, numerical=None, max_lag=0.05) -> dict:
    """The benchmark's criteria for one actuator: J1 (ms), J2, J3 (tracking, :func:`tracking`), and
    with ``x_ref`` (the reference's displacement at the coupling point) J4, J5; ``numerical``
    {name: (x, x_ref)} adds {name: {"nrms": J6/J7, "peak": J8/J9}} under "numerical".

    >>> t = np.arange(1000) * 1e-3
    >>> ref = np.sin(2 * np.pi * t)
    >>> c = criteria(ref, ref, 1e-3, x_ref=0.9 * ref, numerical={"mid": (ref, ref)})
    >>> round(c["J4"], 6), round(c["J5"], 6), c["numerical"]["mid"]
    (11.111111, 11.111111, {'nrms': 0.0, 'peak': 0.0})
    """
    out = tracking(x_meas, x_target, dt, max_lag)
    if x_ref is not None:
        out["J4"] = nrms_error(x_meas, x_ref)
        out["J5"] = peak_error(x_meas, x_ref)
    if numerical:
        out["numerical"] = {name: {"nrms": nrms_error(x, r), "peak": peak_error(x, r)}
                            for name, (x, r) in numerical.items()}
    return out


# -------------------------------------------------------------------- tables

def compare_tables(test, ref, channels=None, undefined="raise") -> dict:
    """:func:`compare` for each channel of two {name: signal} tables.

    ``channels`` defaults to every channel of either table (test order first).
    A channel missing from one side raises KeyError naming it; a channel whose
    signals cannot be compared raises MetricError prefixed with its name, or, with
    ``undefined="record"``, gets ``{"pve": None, "rmsd": None, "cc": None, "undefined": reason}``.

    >>> compare_tables({"u": [0.0, 2.0]}, {"u": [0.0, 1.0]})
    {'u': {'pve': 1.0, 'rmsd': 1.0, 'cc': 1.0}}
    >>> compare_tables({"u": [0.0, 2.0]}, {"u": [0.0, 0.0]}, undefined="record")["u"]["undefined"]
    'x_ref is identically zero: PVE and RMSD are undefined'
    """
    if channels is None:
        channels = list(test) + [c for c in ref if c not in test]
    out = {}
    for c in channels:
        for side, table in (("test", test), ("ref", ref)):
            if c not in table:
                raise KeyError(f"channel {c!r} missing from {side}")
        try:
            out[c] = compare(test[c], ref[c])
        except MetricError as err:
            if undefined != "record":
                raise MetricError(f"channel {c!r}: {err}") from err
            out[c] = {"pve": None, "rmsd": None, "cc": None, "undefined": str(err)}
    return out
