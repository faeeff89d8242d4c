"""The benchmark's baseline without a stability guarantee: Gaussian mixture
regression (the ``gmr`` package, in the ``learn`` extra) of the velocity
on the position, xd = E[xd | x] of a mixture over (x, xd) with as many
components as the LPV-DS model, in the same data frame. Its random-start
rollouts are sorted by how they fail: stopped away from the attractor (a
spurious attractor: the speed fell below 1 % of the demonstrations' mean)
or left the box three times the data's size (divergent)."""

from __future__ import annotations

import importlib.util

import numpy as np

from drake_pbds.core import jit, lpv_gammas
from drake_pbds.learning.demonstrations import Demonstrations
from drake_pbds.learning.lpv_fit import FIT_SAMPLES, data_frame

SPURIOUS_SPEED = 0.01  # of the demonstrations' mean speed: stopped
DIVERGED_BOX = 3.0  # times the data's bounding box, about its centre


def available() -> bool:
    return importlib.util.find_spec("gmr") is not None


class GmrField:
    """xd = s E[zd | z], z = (x - x*) / s, of a ``components``-component
    mixture fitted to (z, zd) by ``gmr``."""

    def __init__(self, demos: Demonstrations, components: int, seed: int = 0):
        from gmr import GMM

        self.attractor, self.scale = data_frame(demos)
        x, xd = demos.stacked()
        keep = np.arange(0, len(x), max(1, len(x) // FIT_SAMPLES))
        z, zd = (x[keep] - self.attractor) / self.scale, xd[keep] / self.scale
        self.dim = z.shape[1]
        gmm = GMM(n_components=components, random_state=seed)
        gmm.from_samples(np.hstack([z, zd]))
        # E[zd | z] = sum_k w_k(z) (mu_k^o + S_k^oi (S_k^ii)^-1 (z - mu_k^i)), the weights
        # w_k the softmax of log pi_k N(z | mu_k^i, S_k^ii): the conditioned mixture's
        # parameters once, not per call as gmr's predict does
        n = self.dim
        S = np.asarray(gmm.covariances, float)
        chol = np.linalg.cholesky(S[:, :n, :n])
        self._whiten = np.ascontiguousarray(np.linalg.inv(chol))
        self._log_weight = np.log(gmm.priors) - np.log(np.diagonal(chol, axis1=1,
                                                                   axis2=2)).sum(axis=1)
        self._means_in = np.ascontiguousarray(gmm.means[:, :n])
        self._means_out = gmm.means[:, n:]
        self._gain = np.linalg.solve(S[:, :n, :n], S[:, :n, n:]).transpose(0, 2, 1)
        self._gammas = jit(lpv_gammas)

    def velocity(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        z = np.ascontiguousarray((x.reshape(-1, self.dim) - self.attractor) / self.scale)
        g = self._gammas(z, self._log_weight, self._means_in, self._whiten)  # (N, K)
        d = z[None] - self._means_in[:, None]  # (K, N, n)
        mean = self._means_out[:, None] + np.matmul(d, self._gain.transpose(0, 2, 1))
        f = self.scale * (g.T[:, :, None] * mean).sum(axis=0)
        return f if x.ndim == 2 else f[0]


def failures(field, ends: np.ndarray, box: np.ndarray, mean_speed: float,
             converged: np.ndarray) -> dict:
    """Of the random starts that did not converge (``converged`` False),
    how many stopped (spurious attractors), diverged, or were still moving
    inside the box at the end of the horizon."""
    centre, half = box.mean(axis=0), 0.5 * (box[1] - box[0])
    finite = np.all(np.isfinite(ends), axis=1)
    outside = ~finite | np.any(np.abs(np.where(finite[:, None], ends, 0.0) - centre)
                               > DIVERGED_BOX * half, axis=1)
    speed = np.full(len(ends), np.inf)
    speed[finite] = np.linalg.norm(field(ends[finite]), axis=1)
    stopped = ~converged & ~outside & (speed < SPURIOUS_SPEED * mean_speed)
    return {"spurious_attractors": int(np.sum(stopped)),
            "diverged": int(np.sum(~converged & outside)),
            "still_moving": int(np.sum(~converged & ~outside & ~stopped))}
