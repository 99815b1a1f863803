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

from collections.abc import Callable

import numpy as np

__all__ = ["pseudo_lidar", "LidarIndex"]

_TWO_PI = 2.0 * np.pi


class LidarIndex:
    """Precomputed index arrays and scratch buffers for a fixed list of objects split into contiguous groups.

    Args:
        group_sizes: number of objects in each group, in observation order.
        num_bins: bins per group.

    Contribution r (0: the object's bin b, 1: b + 1, 2: b - 1, mod n) of object j goes to the flat output
    index ``table[r, j * (n + 1) + b]``: one gather of the (3, N) indices per call. The extra (n + 1)-th
    entry per object maps b = n (theta rounded up to exactly 2 pi) like b = 0.
    """

    def __init__(self, group_sizes: list[int], num_bins: int = 16) -> None:
        if num_bins < 3:
            raise ValueError(f"num_bins must be >= 3 (aliasing touches 3 distinct bins), got {num_bins}")
        n = num_bins
        self.num_bins = n
        self.num_groups = len(group_sizes)
        self.num_objects = int(sum(group_sizes))
        self.size = self.num_groups * n
        b = np.arange(n + 1) % n
        bin_table = np.stack([b, (b + 1) % n, (b - 1) % n])  # (3, n + 1)
        group = np.repeat(np.arange(self.num_groups), group_sizes).astype(np.intp)
        # (3, N * (n + 1)): entry [r, j * (n + 1) + b] is contribution r's output index for object j in bin b
        self.table = (group[None, :, None] * n + bin_table[:, None, :]).reshape(3, -1).astype(np.intp)
        # object j's first entry in a row of table, as a float: added to the bin (an integral float)
        self.row_offset = np.arange(self.num_objects, dtype=np.float64) * (n + 1)
        self.fill = self._kernel()

    def _kernel(self) -> Callable[[np.ndarray, np.ndarray, float, np.ndarray], None]:
        """The lidar of these groups as a closure over its scratch buffers.

        ``fill(rel (N, 3), mat2 (3, 2), max_dist, out)`` writes the readings into the zero-filled ``out``.
        Every call is a ufunc with its output given and its constants as 0-d arrays (a Python float costs
        a conversion per call): 17 numpy calls for any number of objects and groups.
        """
        N, n = self.num_objects, self.num_bins
        table, row_offset = self.table, self.row_offset
        ego = np.empty((N, 2))  # egocentric (x, y) of each object
        x, y = ego[:, 0], ego[:, 1]
        val = np.empty((3, N))  # per contribution: reading, alpha * reading, (1 - alpha) * reading
        reading, val_next, val_prev = val[0], val[1], val[2]
        val_flat = val.reshape(-1)
        theta = np.empty(N)  # the angle in bin units
        whole = np.empty(N)  # floor(theta): the bin, as a float
        alpha = np.empty(N)  # theta - floor(theta): the fractional position inside the bin
        beta = np.empty(N)  # 1 - alpha
        row = np.empty(N)  # row_offset + bin, an integral float
        idx = np.empty((3, N), np.intp)
        idx_flat = idx.reshape(-1)
        if N and not (np.shares_memory(val_flat, val) and np.shares_memory(idx_flat, idx)):  # pragma: no cover
            raise AssertionError("flat views of the lidar buffers are copies")
        zero, one, bins_per_rad, num_bins = np.array(0.0), np.array(1.0), np.array(n / _TWO_PI), np.array(float(n))
        scale: dict[float, np.ndarray] = {}  # max_dist -> the 0-d array -1 / max_dist
        matmul, hypot, arctan2, remainder, floor = np.matmul, np.hypot, np.arctan2, np.remainder, np.floor
        subtract, multiply, add, maximum, intp = np.subtract, np.multiply, np.add, np.maximum, np.intp
        maximum_at = np.maximum.at

        def fill(rel: np.ndarray, mat2: np.ndarray, max_dist: float, out: np.ndarray) -> None:
            neg_inv = scale.get(max_dist)
            if neg_inv is None:
                neg_inv = scale[max_dist] = np.array(-1.0 / max_dist)
            matmul(rel, mat2, ego)
            hypot(x, y, reading)
            multiply(reading, neg_inv, reading)
            add(reading, one, reading)
            maximum(reading, zero, out=reading)  # = max(0, max_dist - d) / max_dist (clamped: see the test of -0.0)
            # theta in bin units, in [0, n]; mod 2 pi may round up to exactly 2 pi (bin n, handled as bin 0)
            arctan2(y, x, theta)
            multiply(theta, bins_per_rad, theta)
            remainder(theta, num_bins, theta)
            floor(theta, whole)
            subtract(theta, whole, alpha)  # exact
            multiply(alpha, reading, val_next)
            subtract(one, alpha, beta)
            multiply(beta, reading, val_prev)
            add(whole, row_offset, row)
            table.take(row.astype(intp), 1, idx)
            maximum_at(out, idx_flat, val_flat)

        return fill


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
    if index.num_objects:
        index.fill(rel, mat[:, :2], max_dist, out)
    return out
