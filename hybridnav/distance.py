"""The exact Euclidean distance transform, the same to the bit on every run.

OpenCV's exact mode (`cv2.distanceTransform(img, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)`, opencv-python 5.1.0)
returns float32 distances that differ by one ulp from call to call on the same image, even on one thread:
a rough world's relief is carved from such distances, so `data generate` wrote different recordings from the
same seed, and a resumed `eval run` stored difficulty figures a last digit away from an uninterrupted one.

This is Felzenszwalb and Huttenlocher's lower-envelope transform ("Distance Transforms of Sampled Functions",
Theory of Computing 8, 2012), one pass per axis. Between cell centres the squared distance is an integer; it
is kept exact in int64, and only the last square root is floating point.
"""

from __future__ import annotations

import numba
import numpy as np

_FAR = np.int64(1) << np.int64(50)  # "no target on this line yet": beyond any squared distance of a real map


@numba.njit(cache=True, nogil=True)
def _line(f: np.ndarray, out: np.ndarray, v: np.ndarray, z: np.ndarray) -> None:
    """out[q] = min over p of (q - p)² + f[p], for the finite entries of f (all _FAR when there are none)."""
    n = f.shape[0]
    k = -1
    for q in range(n):
        if f[q] >= _FAR:
            continue
        if k < 0:
            k = 0
            v[0] = q
            z[0] = -np.inf
            z[1] = np.inf
            continue
        s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * (q - v[k]))
        while s <= z[k]:
            k -= 1
            s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * (q - v[k]))
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = np.inf
    if k < 0:
        out[:] = _FAR
        return
    j = 0
    for q in range(n):
        while z[j + 1] < q:
            j += 1
        d = q - v[j]
        out[q] = d * d + f[v[j]]


@numba.njit(cache=True, nogil=True)
def _squared(target: np.ndarray) -> np.ndarray:
    h, w = target.shape
    cols = np.empty((h, w), dtype=np.int64)
    f = np.empty(max(h, w), dtype=np.int64)
    out = np.empty(max(h, w), dtype=np.int64)
    v = np.empty(max(h, w), dtype=np.int64)
    z = np.empty(max(h, w) + 1, dtype=np.float64)
    for c in range(w):
        for r in range(h):
            f[r] = 0 if target[r, c] else _FAR
        _line(f[:h], out[:h], v, z)
        cols[:, c] = out[:h]
    for r in range(h):
        _line(cols[r], out[:w], v, z)
        cols[r] = out[:w]
    return cols


def exact_distance(image: np.ndarray) -> np.ndarray:
    """(H, W) float64 cells from each cell centre to the nearest cell centre where `image` is 0, as OpenCV's
    DIST_L2 / DIST_MASK_PRECISE defines it; inf everywhere when no cell is 0."""
    squared = _squared(np.asarray(image) == 0)
    return np.where(squared >= _FAR, np.inf, np.sqrt(squared.astype(np.float64)))
