"""The RTHS benchmark's sensor noise, sample for sample: its generator, its seed, one sequence for both sensors.

The benchmark (Silva et al. 2020, companion package "RTHS code RT V23") adds its sensor noise in
its Simulink model (``SENSORS``: two "Band-Limited White Noise" blocks, one on the LVDT, one on the
load cell, sample time dt, both seeded ``double(Seed_snr.Seed)`` in F1_input_file.m). Such a block
is a Random Number block times sqrt(Cov / Ts), and a Random Number block draws

    u_{i+1} = 16807 u_i  mod (2^31 - 1),   U_i = u_i / (2^31 - 1)      (Park & Miller's minimal standard)
    z = v1 sqrt(-2 ln s / s),  v1, v2 = 2 U - 1 (two draws),  s = v1^2 + v2^2, drawn again while s > 1
                                                                       (Marsaglia's polar method, one of the pair)

from a state scrambled from its seed (:func:`state_of_seed`: seed 0, which is not a valid state,
becomes 1144108930). Its output at t_k is the k-th normal (k = 0 at t = 0), held over the sample.
Two blocks with one seed give one sequence: the benchmark's displacement noise and force noise
are the same normals, scaled.

Which seed made its Table 3: F1_input_file.m's nominal run calls ``seed = rng(123)``, which returns
the generator's settings *before* the call (a fresh MATLAB's default, seed 0), then ``Seed_snr =
rng(seed)`` twice: the second returns the settings the first restored, so ``Seed_snr.Seed`` = 0.

>>> MinimalStandardNormal(0).standard_normal(3).round(6).tolist()
[1.164954, 0.626839, 0.07508]
>>> state_of_seed(0), state_of_seed(1)
(1144108930, 65536)
"""

from __future__ import annotations

import numpy as np

__all__ = ["MODULUS", "state_of_seed", "MinimalStandardNormal"]

MODULUS = 2**31 - 1
MULTIPLIER = 16807  # 7^5


def state_of_seed(seed: int) -> int:
    """The Random Number block's state for ``seed`` (a whole number >= 0): its 16-bit halves mixed,
    (s - (s >> 16 << 16) + (s & 2^15)) << 16 + (s & 2^15) + (s >> 16) mod 2^32, kept in 1..2^31 - 2."""
    s = int(seed) % 2**32
    hi, mid = s >> 16, s & 0x8000
    s = ((((s - (hi << 16)) + mid) << 16) + mid + hi) % 2**32
    return 1144108930 if s < 1 else min(s, MODULUS - 1)


def _powers(count: int) -> np.ndarray:
    """16807^j mod (2^31 - 1) for j = 1..count (int64; each product below 2^62), by doubling."""
    out = np.empty(count, dtype=np.int64)
    out[0], filled = MULTIPLIER, 1
    while filled < count:
        step = min(filled, count - filled)
        out[filled:filled + step] = out[:step] * out[filled - 1] % MODULUS
        filled += step
    return out


CHUNK = _powers(8192)  # uniforms per vectorised draw: u_{i+j} = 16807^j u_i mod (2^31 - 1)


class MinimalStandardNormal:
    """Standard normals as the benchmark's noise blocks draw them (module doc), ``standard_normal(n)`` as numpy's.

    Each try of the polar method takes two consecutive uniforms, so the stream splits into fixed pairs:
    a chunk of them is drawn at once (:data:`CHUNK`), the accepted pairs give the normals in order and
    the state is left just after the last pair used."""

    def __init__(self, seed: int = 0):
        self.state = state_of_seed(seed)

    def standard_normal(self, n: int) -> np.ndarray:
        out, have = np.empty(int(n)), 0
        while have < out.size:
            states = CHUNK * self.state % MODULUS
            v = 2.0 * (states * 4.6566128752457969e-10) - 1.0  # 1 / (2^31 - 1), as the block multiplies
            v1, v2 = v[0::2], v[1::2]
            s = v1 * v1 + v2 * v2
            accepted = np.flatnonzero(s <= 1.0)
            need = out.size - have
            take = accepted[:need]
            self.state = int(states[2 * take[-1] + 1] if accepted.size >= need else states[-1])
            out[have:have + take.size] = v1[take] * np.sqrt(-2.0 * np.log(s[take]) / s[take])
            have += take.size
        return out
