"""The GMR baseline (drake_pbds.learning.baseline): its batched conditional
mean is gmr's own predict, and failed random starts are sorted into
stopped, diverged and still moving."""

import numpy as np
import pytest

from drake_pbds.learning import baseline
from drake_pbds.learning.demonstrations import from_arrays
from drake_pbds.learning.lpv_fit import data_frame

pytestmark = pytest.mark.skipif(not baseline.available(),
                                reason="the GMR baseline needs the learn extra (gmr)")


@pytest.mark.slow  # importing gmr (scipy.stats) alone takes ~3 s
def test_the_batched_gmr_field_is_gmrs_own_prediction():
    from gmr import GMM

    rng = np.random.default_rng(0)
    t = np.linspace(0, 3, 60)
    x = np.concatenate([np.column_stack([np.exp(-t) * np.cos(3 * t + k),
                                         np.exp(-t) * np.sin(3 * t + k)]) for k in range(3)])
    x += 1e-3 * rng.normal(size=x.shape)  # not on three curves exactly
    demos = from_arrays(x, np.repeat(np.arange(3), 60), np.tile(t, 3), source="spiral")
    field = baseline.GmrField(demos, 2, seed=1)
    attractor, scale = data_frame(demos)
    z = (np.concatenate([d.positions for d in demos.demos]) - attractor) / scale
    zd = np.concatenate([d.velocities for d in demos.demos]) / scale
    keep = np.arange(0, len(z), max(1, len(z) // 1000))
    gmm = GMM(n_components=2, random_state=1)
    gmm.from_samples(np.hstack([z[keep], zd[keep]]))
    probe = rng.uniform(-1, 1, (40, 2))
    expected = scale * gmm.predict(np.arange(2), (probe - attractor) / scale)
    assert np.allclose(field.velocity(probe), expected, rtol=1e-10, atol=1e-12)


def test_failed_starts_are_sorted():
    box = np.array([[-1.0, -1.0], [1.0, 1.0]])
    ends = np.array([[0.0, 0.0], [0.5, 0.5], [10.0, 0.0], [np.nan, 0.0], [0.2, -0.3]])
    speed = {(0.5, 0.5): 0.0, (0.2, -0.3): 1.0}
    field = lambda x: np.array([[speed.get(tuple(p), 0.0), 0.0] for p in x])  # noqa: E731
    converged = np.array([True, False, False, False, False])
    assert baseline.failures(field, ends, box, 1.0, converged) == {
        "spurious_attractors": 1, "diverged": 2, "still_moving": 1}
