"""A plain NumPy statement of the magnetic-attachment rule, written independently of cpp/magnet.cpp.

It works with world-space corner and normal vectors instead of the kernel's local frame, and with
dense point-to-segment distances instead of the kernel's separating-axis early exit, so that a bug
in one is unlikely to be repeated in the other.
"""

from __future__ import annotations

import numpy as np


def corners(square: np.ndarray) -> np.ndarray:
    """(4, 2) corners of a square (x, y, angle, half)."""
    x, y, angle, half = square
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    unit = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)
    return np.array([x, y]) + half * unit @ rot.T


def face_normals(angle: float) -> np.ndarray:
    """(4, 2) outward unit normals of a square's faces."""
    k = angle + np.arange(4) * np.pi / 2
    return np.stack([np.cos(k), np.sin(k)], axis=1)


def _segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each of P points (P, 2) to each of S segments a->b (S, 2): (P, S)."""
    ab = b - a  # (S, 2)
    ap = points[:, None, :] - a[None, :, :]  # (P, S, 2)
    t = np.clip(np.einsum("psk,sk->ps", ap, ab) / np.einsum("sk,sk->s", ab, ab), 0.0, 1.0)  # (P, S)
    closest = a[None] + t[..., None] * ab[None]  # (P, S, 2)
    return np.linalg.norm(points[:, None, :] - closest, axis=-1)


def _inside(points: np.ndarray, square: np.ndarray) -> np.ndarray:
    """Which points (P, 2) lie inside the closed square."""
    x, y, angle, half = square
    local = (points - [x, y]) @ np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return np.all(np.abs(local) <= half, axis=1)


def _cross(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _edges_cross(p: np.ndarray, q: np.ndarray) -> bool:
    """Whether any edge of polygon p properly crosses any edge of polygon q: each edge's ends lie
    strictly on opposite sides of the other's line. Ends within rounding of the other's line do not
    count (collinear edges give four cross products of order 1e-16 with random signs); where they
    touch, the corner-to-segment distances in `distance` are already 0."""
    for k in range(4):
        a, b = p[k], p[(k + 1) % 4]
        for m in range(4):
            c, d = q[m], q[(m + 1) % 4]
            eps = 1e-12 * np.linalg.norm(b - a) * np.linalg.norm(d - c)
            d1 = _cross(b - a, c - a)
            d2 = _cross(b - a, d - a)
            d3 = _cross(d - c, a - c)
            d4 = _cross(d - c, b - c)
            if min(abs(d1), abs(d2), abs(d3), abs(d4)) > eps and d1 * d2 < 0 and d3 * d4 < 0:
                return True
    return False


def distance(sa: np.ndarray, sb: np.ndarray) -> float:
    """Shortest distance between two squares, 0 if they intersect."""
    p, q = corners(sa), corners(sb)
    if _inside(p, sb).any() or _inside(q, sa).any() or _edges_cross(p, q):
        return 0.0
    d_pq = _segment_distances(p, q, np.roll(q, -1, axis=0))
    d_qp = _segment_distances(q, p, np.roll(p, -1, axis=0))
    return float(min(d_pq.min(), d_qp.min()))


def pair_metrics(sa: np.ndarray, sb: np.ndarray) -> dict:
    """Everything the rule looks at for the ordered pair (a, b), and the snapped pose of b."""
    ca, cb = sa[:2], sb[:2]
    na = face_normals(sa[2])
    fa = int(np.argmax(na @ (cb - ca)))  # a's face that b lies beyond
    n = na[fa]
    t = np.array([-n[1], n[0]])
    nb = face_normals(sb[2])
    fb = int(np.argmin(nb @ n))  # b's face that looks back at a
    turn = float(np.arctan2(_cross(-nb[fb], n), -nb[fb] @ n))  # from b's face normal to a's
    misalignment = abs(turn)

    def shared_with_a(square: np.ndarray) -> float:
        """Length of a's facing edge that square's facing face covers, negative where none: that
        face's corners are the square's two closest to a along n."""
        q = corners(square)
        lo, hi = np.sort(q[np.argsort(q @ n)[:2]] @ t - ca @ t)
        return min(sa[3], hi) - max(-sa[3], lo)

    shared = shared_with_a(sb)
    overlap = max(0.0, shared) / (2 * min(sa[3], sb[3]))
    along = (cb - ca) @ n
    snapped_xy = ca + (sa[3] + sb[3]) * n + ((cb - ca) @ t) * t
    snapped = np.array([*snapped_xy, sb[2] + turn])
    snapped_shared = shared_with_a(np.array([*snapped, sb[3]]))
    return {
        "misalignment": misalignment,
        "distance": distance(sa, sb),
        "overlap": overlap,
        "shared": shared,
        "along": along,
        "snapped": snapped,
        "snapped_shared": snapped_shared,
    }


def connects(m: dict, sa, sb, angle_tol: float, gap_tol: float, min_overlap: float) -> bool:
    return (
        m["misalignment"] <= angle_tol
        and m["along"] >= sa[3] + sb[3] - gap_tol
        and m["distance"] <= gap_tol
        and m["shared"] > 0  # corners meeting share no edge, whatever min_overlap
        and m["overlap"] >= min_overlap
        and m["snapped_shared"] > 0  # the snap must leave the edges flush, not corner to corner
    )
