"""Right or refused over the input space: hypothesis draws set-ups nobody wrote
(tests/input_space.py: 1-5 spans, separate or continuous, 0-5 % damping, 10-100 elements per
span, moving_force / sdof / quarter_car (suspension zeta_v 0-0.30) / train of 1-5 cars,
20-420 km/h, dt 0.25-5 ms, roughness none, A-D or a table at 25-100 mm, run.tolerance 0.5 or
2 %) and every engine's verified run must either refuse in one line or be accepted with every
verified channel within run.tolerance of the same engine at a quarter of its step and its
midspan displacement within run.tolerance of the independent modal solution; never a
divergence, a failure or a non-finite result.

CI's share is a fixed seed and a few examples from the space with its cost-setting sizes narrowed
(``input_space.CI_RANGES``: 1-2 spans of 10-30 elements, 1-2 cars, a first step of 1-5 ms; a few
minutes on a quiet 2-core machine); ``VBCS_HYPOTHESIS_EXAMPLES=N`` draws N from the whole space
(the README's table: ``python tests/accuracy_table.py``); ``VBCS_HYPOTHESIS_SEED=S`` draws with
seed S (S + 1 for Exudyn) instead of the fixed ones.
"""

import os

import pytest
from hypothesis import HealthCheck, Phase, given, seed, settings

import input_space as space

N = int(os.environ.get("VBCS_HYPOTHESIS_EXAMPLES", "0"))
SEED = int(os.environ.get("VBCS_HYPOTHESIS_SEED", "20261216"))
SPACE = space.RANGES if N else space.CI_RANGES
COMMON = dict(deadline=None, database=None, suppress_health_check=list(HealthCheck),
              phases=[Phase.explicit, Phase.generate])  # no shrinking: one failing draw is reported as drawn


@pytest.mark.heavy
@seed(SEED)
@settings(max_examples=N or 6, **COMMON)
@given(space.draws(SPACE))
def test_handcoded_integrators_are_right_or_refused(tmp_path_factory, d):
    space.check(d, tmp_path_factory.getbasetemp(), space.ENGINES[:3])


@pytest.mark.heavy
@seed(SEED + 1)
@settings(max_examples=max(N // 3, 3) if N else 3, **COMMON)
@given(space.draws(SPACE))
def test_exudyn_is_right_or_refused(tmp_path_factory, d):
    space.check(d, tmp_path_factory.getbasetemp(), space.ENGINES[3:])


def test_the_reference_reads_a_harmonic_profile_through_a_fine_table():
    # the reference's roughness: 2 mm cubic Hermite of r and r' of a class D profile (1024 harmonics) against
    # the profile itself at 5000 random positions; bounds 10x the estimates in FineProfile's docstring
    import numpy as np

    from vbcs_mb.roughness import ISO_CLASSES, HarmonicProfile

    p = HarmonicProfile.generate(ISO_CLASSES["D"], 5)
    f = space.FineProfile(p, -50.0, 300.0)
    x = np.random.default_rng(1).uniform(-50.0, 300.0, 5000)
    (r, rx), (fr, frx) = p.evaluate(x), f.evaluate(x)
    assert np.abs(fr - r).max() < 4e-8 * np.abs(r).max()
    assert np.abs(frx - rx).max() < 1e-5 * np.abs(rx).max()
