"""Safety-Gymnasium's pseudo-lidar, vectorised over every object of every lidar group at once.

For an object at world position p and the agent at position a with rotation matrix R (body to world):

- the egocentric vector is ``v = (p_x - a_x, p_y - a_y, -a_z) @ R`` (the object is taken at z = 0) and only
  its xy part is used: distance ``d = |v_xy|``, angle ``theta = atan2(v_y, v_x) mod 2 pi``;
- the bin is ``floor(theta / (2 pi / n))`` (bin 0 starts at the body +x axis, counter-clockwise);
- the reading is ``s = max(0, max_dist - d) / max_dist`` (linear, 1 at the agent, 0 beyond max_dist);
- with aliasing, alpha = the fractional position of theta inside its bin; bin+1 gets alpha * s and bin-1
  gets (1 - alpha) * s (indices mod n);
- every bin of a group holds the max over the group's objects of what they give it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["pseudo_lidar", "LidarIndex"]

_TWO_PI = 2.0 * np.pi


class LidarIndex:
    """Precomputed index arrays and scratch buffers for a fixed list of objects split into contiguous groups.

    Args:
        group_sizes: number of objects in each group, in observation order.
        num_bins: bins per group.
    """

    def __init__(self, group_sizes: list[int], num_bins: int = 16) -> None:
        if num_bins < 3:
            raise ValueError(f"num_bins must be >= 3 (aliasing touches 3 distinct bins), got {num_bins}")
        self.num_bins = num_bins
        self.num_groups = len(group_sizes)
        self.num_objects = int(sum(group_sizes))
        self.size = self.num_groups * num_bins
        # Row r of bin_table maps an object's bin b to the r-th bin it writes: b itself, b + 1, b - 1
        # (mod n). One extra column maps b = n (theta rounded up to exactly 2 pi) like b = 0.
        b = np.arange(num_bins + 1) % num_bins
        self.bin_table = np.stack([b, (b + 1) % num_bins, (b - 1) % num_bins])
        # The flat output index of contribution r of object j in bin b is table[key[r, j] + b]: one gather per
        # call. table holds, for every (r, group), the group's block offset plus bin_table[r] (n + 1 entries).
        group = np.repeat(np.arange(self.num_groups), group_sizes).astype(np.intp)
        block = (np.arange(3)[:, None] * self.num_groups + np.arange(self.num_groups)[None, :]) * (num_bins + 1)
        self.table = (np.arange(self.num_groups)[None, :, None] * num_bins + self.bin_table[:, None, :]).ravel()
        self.key = block[:, group]  # (3, num_objects)
        # weights of the 3 contributions, times the reading: row 0 stays 1, rows 1-2 are alpha, 1 - alpha
        self._weights = np.ones((3, self.num_objects))
        self._val = np.empty((3, self.num_objects))
        self._idx = np.empty((3, self.num_objects), np.intp)
        # scratch for the egocentric vectors and their views (x, y columns), reused every call
        self._ego = np.empty((self.num_objects, 2))
        self._x, self._y = self._ego[:, 0], self._ego[:, 1]


def pseudo_lidar(
    rel: np.ndarray,
    mat: np.ndarray,
    index: LidarIndex,
    max_dist: float,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Lidar readings for all groups, flat (num_groups * num_bins,), each in [0, 1].

    Args:
        rel: (N, 3) world vectors from the agent to each object, ``(p_x - a_x, p_y - a_y, -a_z)``, grouped
            contiguously in the order ``index`` was built with.
        mat: (3, 3) agent rotation matrix (body to world, MuJoCo's ``xmat``), or its first two columns (3, 2).
        index: the groups' index arrays.
        max_dist: lidar range (m).
        out: optional zero-filled (num_groups * num_bins,) array to write into.
    """
    if out is None:
        out = np.zeros(index.size)
    if index.num_objects == 0:
        return out
    n = index.num_bins
    np.matmul(rel, mat[:, :2], out=index._ego)
    x, y = index._x, index._y
    reading = np.hypot(x, y)
    reading *= -1.0 / max_dist
    reading += 1.0
    np.maximum(reading, 0.0, out=reading)  # = max(0, max_dist - d) / max_dist
    # theta in bin units, in [0, n]; theta mod 2 pi may round up to exactly 2 pi (bin n, handled as bin 0)
    f = np.arctan2(y, x)
    f *= n / _TWO_PI
    f %= n
    b = f.astype(np.intp)
    w, val = index._weights, index._val
    np.subtract(f, b, out=w[1])  # alpha: the fractional position inside the bin
    np.subtract(1.0, w[1], out=w[2])
    np.multiply(w, reading, out=val)
    idx = np.add(index.key, b, out=index._idx)
    np.maximum.at(out, index.table.take(idx), val)
    return out
