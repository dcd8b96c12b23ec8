"""Python facade over the C++ magnetic-attachment kernel ``coil._magnet``.

The rule of Magnetic Blocks (COIL, AAAI-24, "Experiments / Environments"): two blocks connect when
their facing edges are parallel and close. This module is the only place that calls the kernel.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from coil import _magnet


class Connections(NamedTuple):
    """Pairs of squares whose facing edges qualify, one row per pair."""

    pairs: np.ndarray  # int64 (M, 2): (i, j) with i < j
    poses: np.ndarray  # float64 (M, 3): x, y, angle that put square j flush against square i
    gaps: np.ndarray  # float64 (M,): distance between the two squares, 0 when they intersect
    overlaps: np.ndarray  # float64 (M,): shared edge length over the shorter edge length


def _as_squares(squares, name: str) -> np.ndarray:
    if isinstance(squares, np.ndarray) and squares.dtype == np.float64:
        return squares  # the kernel reads strided float64 arrays as they are
    arr = np.asarray(squares)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be a real-valued numeric array, got dtype {arr.dtype}")
    return np.ascontiguousarray(arr, dtype=np.float64)


def find_connections(squares, angle_tol: float, gap_tol: float, min_overlap: float) -> Connections:
    """Find the pairs of oriented squares that snap together.

    Args:
        squares: (N, 4) array of x, y, angle (radians), half side length.
        angle_tol: largest misalignment of the facing edges, radians, in [0, pi/4]. Squares have
            quarter-turn symmetry, so misalignment is measured modulo 90 degrees.
        gap_tol: largest distance between the two squares (world units).
        min_overlap: smallest shared length of the facing edges, as a fraction of the shorter
            edge, in [0, 1]. Some shared length is always needed, both as the edges are and
            once snapped (a large misalignment with a small ``min_overlap`` could otherwise snap
            two squares corner to corner).

    Returns:
        A :class:`Connections` with one row per qualifying pair, ordered by (i, j).

    Raises:
        ValueError: on a wrong shape or dtype, a NaN or inf, a non-positive half size, or a
            tolerance out of range.
    """
    pairs, poses, gaps, overlaps = _magnet.find_connections(
        _as_squares(squares, "squares"), float(angle_tol), float(gap_tol), float(min_overlap)
    )
    return Connections(pairs, poses, gaps, overlaps)


def square_distance(square_a, square_b) -> float:
    """Shortest distance between two squares given as (x, y, angle, half); 0 if they intersect."""
    pair = np.stack([_as_squares(square_a, "square_a"), _as_squares(square_b, "square_b")])
    if pair.shape != (2, 4):
        raise ValueError("each square must be a sequence of 4 numbers: x, y, angle, half_size")
    return _magnet.square_distance(pair)
