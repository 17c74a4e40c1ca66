"""The probit map of the sampler-contraction experiment: uniform controls become
standard normal (before the scale), the faces land on ±1, and the inverse
returns every control inside [-1 + 2δ, 1 - 2δ] exactly."""

import numpy as np

from experiments.duo_variants import sampler_contraction as sc


def test_uniform_controls_map_to_a_standard_normal_and_the_faces_to_one():
    u = np.random.default_rng(0).uniform(-1.0, 1.0, (200_000, 2))
    x = sc.to_probit(u) * sc._probit_scale()
    # standard errors of the mean and std at n = 400,000: 0.0016 and 0.0011
    assert abs(x.mean()) < 0.01 and abs(x.std() - 1.0) < 0.01
    assert abs(np.mean(np.abs(x) > 1.959964) - 0.05) < 0.002  # the normal's 5 % tails
    np.testing.assert_array_equal(sc.to_probit(np.array([-1.0, 1.0])), [-1.0, 1.0])


def test_the_inverse_returns_the_control_inside_the_faces_margin():
    u = np.linspace(-1.0, 1.0, 2001)
    back = sc.from_probit(sc.to_probit(u))
    inner = np.abs(u) <= 1.0 - 2.0 * sc.PROBIT_DELTA
    np.testing.assert_allclose(back[inner], u[inner], atol=1e-12)
    assert np.all(np.abs(back) <= 1.0 - 2.0 * sc.PROBIT_DELTA + 1e-12)
    # any real x maps into the box
    assert np.all(np.abs(sc.from_probit(np.array([-50.0, -2.0, 0.0, 3.0, 50.0]))) <= 1.0)


def test_the_unscaled_map_has_unit_variance_and_the_same_inverse():
    u = np.random.default_rng(1).uniform(-1.0, 1.0, (200_000, 2))
    x = sc.to_probit(u, scaled=False)
    assert abs(x.std() - 1.0) < 0.01
    np.testing.assert_allclose(x, sc.to_probit(u) * sc._probit_scale(), rtol=1e-12)
    np.testing.assert_allclose(sc.from_probit(x, scaled=False), sc.from_probit(sc.to_probit(u)),
                               atol=1e-12)
