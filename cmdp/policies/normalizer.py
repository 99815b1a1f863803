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
        self._scratch: dict = {}  # float64 work arrays of update and normalize(out=), by shape

    def update(self, batch: np.ndarray) -> None:
        """Merge a batch ``[B, *shape]`` into the running statistics.

        The batch's mean and population variance are numpy's ``mean(axis=0)`` / ``var(axis=0)`` to the last
        bit, written as the same ufunc calls without their Python wrappers (the rollout calls this every step
        on 2 rows, where the wrappers cost more than the arithmetic).
        """
        batch = np.asarray(batch, dtype=np.float64).reshape(-1, *self.mean.shape)
        n = batch.shape[0]
        work = self.__dict__.setdefault("_scratch", {})  # (an unpickled older one has none)
        bufs = work.get(batch.shape)
        if bufs is None:  # the batch's mean and variance, its deviations and n, reused at every call of a shape
            bufs = work[batch.shape] = (np.empty(self.mean.shape), np.empty(self.mean.shape),
                                        np.empty(batch.shape), np.array(float(n)))
        mean, var, dev, n_ = bufs
        # positional outputs and 0-d float64 scalars: the same float64 ufunc loops as ``/ n`` etc., with less
        # argument handling than out= keywords and Python-float scalars take (see docs/speed.md)
        np.divide(np.add.reduce(batch, 0, None, mean), n_, mean)
        np.subtract(batch, mean, dev)
        np.divide(np.add.reduce(np.multiply(dev, dev, dev), 0, None, var), n_, var)
        self._merge(mean, var, float(n), n_)

    def merge(self, mean: np.ndarray, var: np.ndarray, count: float) -> None:
        """Merge statistics (mean, population variance, count) of another set of observations."""
        if count <= 0:
            return
        self._merge(mean, var, count, np.array(float(count)))

    def _merge(self, mean: np.ndarray, var: np.ndarray, count: float, count_: np.ndarray) -> None:
        """``merge`` with ``count`` also as a 0-d float64 array ``count_``."""
        total = self.count + count
        total_, self_count = np.array(total), np.array(self.count)
        delta = np.subtract(mean, self.mean)
        # m2 = self.var * self.count + var * count + delta**2 * self.count * count / total, term by term in that
        # order (delta**2 is numpy's square, delta * delta), into two arrays instead of seven
        m2 = np.multiply(self.var, self_count)
        term = np.multiply(var, count_)
        np.add(m2, term, m2)
        np.multiply(delta, delta, term)
        np.multiply(term, self_count, term)
        np.multiply(term, count_, term)
        np.divide(term, total_, term)
        np.add(m2, term, m2)
        np.multiply(delta, count_, delta)
        self.mean = np.add(self.mean, np.divide(delta, total_, delta))
        self.var = np.divide(m2, total_, m2)
        self.count = total

    def normalize(self, obs: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Normalise ``obs`` ``[..., *shape]`` with the current statistics; returns float32 (written into ``out``
        and returned, where given: a float32 array of ``obs``'s shape, e.g. the rollout's epoch buffer)."""
        if out is not None:
            work = self.__dict__.setdefault("_scratch", {})  # (an unpickled older one has none)
            scratch = work.get(("normalize", obs.shape))
            if scratch is None:
                scratch = work[("normalize", obs.shape)] = np.empty(obs.shape, dtype=np.float64)
            consts = work.get("consts")
            if consts is None or consts[0] != (self.eps, self.clip):  # 0-d float64 eps, -clip, clip
                consts = work["consts"] = ((self.eps, self.clip), np.array(float(self.eps)),
                                           np.array(-float(self.clip)), np.array(float(self.clip)))
            _, eps, low, high = consts
            np.subtract(obs, self.mean, scratch)  # float64: obs cast exactly first, as np.asarray did
            np.divide(scratch, np.sqrt(np.add(self.var, eps)), scratch)
            np.minimum(np.maximum(scratch, low, out=scratch), high, out=scratch)
            np.copyto(out, scratch)  # the float32 rounding astype makes
            return out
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

    def normalize(self, obs: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        if out is None:
            return np.asarray(obs, dtype=np.float32)
        np.copyto(out, obs, casting="unsafe")  # astype's cast
        return out
