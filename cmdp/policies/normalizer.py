"""Running observation normalisation (mean/variance over every observation seen, in float64)."""

from __future__ import annotations

import numpy as np


class RunningNormalizer:
    """Normalise observations as ``clip((x - mean) / sqrt(var + eps), -clip, clip)``.

    Statistics are merged batch by batch with the parallel-variance formula (Chan et al.), so updating with
    a batch equals updating with its rows one at a time. ``update=False`` freezes it (evaluation).
    """

    def __init__(self, shape: tuple[int, ...], clip: float = 10.0, eps: float = 1e-8) -> None:
        self.mean = np.zeros(shape, dtype=np.float64)
        self.var = np.ones(shape, dtype=np.float64)
        self.count = 0.0
        self.clip = clip
        self.eps = eps

    def update(self, batch: np.ndarray) -> None:
        """Merge a batch ``[B, *shape]`` into the running statistics.

        The batch's mean and population variance are numpy's ``mean(axis=0)`` / ``var(axis=0)`` to the last
        bit, written as the same ufunc calls without their Python wrappers (the rollout calls this every step
        on 2 rows, where the wrappers cost more than the arithmetic).
        """
        batch = np.asarray(batch, dtype=np.float64).reshape(-1, *self.mean.shape)
        n = batch.shape[0]
        mean = np.add.reduce(batch, axis=0) / n
        dev = batch - mean
        self.merge(mean, np.add.reduce(np.multiply(dev, dev, out=dev), axis=0) / n, float(n))

    def merge(self, mean: np.ndarray, var: np.ndarray, count: float) -> None:
        """Merge statistics (mean, population variance, count) of another set of observations."""
        if count <= 0:
            return
        total = self.count + count
        delta = mean - self.mean
        m2 = self.var * self.count + var * count + delta**2 * self.count * count / total
        self.mean = self.mean + delta * count / total
        self.var = m2 / total
        self.count = total

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Normalise ``obs`` ``[..., *shape]`` with the current statistics; returns float32."""
        out = np.asarray(obs, dtype=np.float64) - self.mean
        np.divide(out, np.sqrt(self.var + self.eps), out=out)
        # np.clip's value, without its wrapper (maximum/minimum propagate NaN as clip does)
        np.minimum(np.maximum(out, -self.clip, out=out), self.clip, out=out)
        return out.astype(np.float32)

    def state_dict(self) -> dict:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count}

    def load_state_dict(self, state: dict) -> None:
        self.mean = np.asarray(state["mean"], dtype=np.float64).copy()
        self.var = np.asarray(state["var"], dtype=np.float64).copy()
        self.count = float(state["count"])


class IdentityNormalizer(RunningNormalizer):
    """No normalisation (``obs_normalize=False``): a cast to float32."""

    def update(self, batch: np.ndarray) -> None:
        pass

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(obs, dtype=np.float32)
