"""The C++ magnetic-attachment kernel against a NumPy reference and against Box2D's own geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

import magnet_reference as ref
from coil import _magnet
from coil.envs.magnet import find_connections, square_distance
from coil.envs.magnetic_blocks import ANGLE_TOLERANCE, BLOCK_HALF, GAP_TOLERANCE, MIN_EDGE_OVERLAP
from coil.envs.physics import b2

finite = dict(allow_nan=False, allow_infinity=False)
tolerances = st.tuples(
    st.floats(0.0, 0.4, **finite),  # angle_tol
    st.floats(0.0, 0.15, **finite),  # gap_tol
    st.floats(0.0, 1.0, **finite),  # min_overlap
)


@st.composite
def square(draw):
    return np.array(
        [
            draw(st.floats(-3, 3, **finite)),
            draw(st.floats(-3, 3, **finite)),
            draw(st.floats(-math.pi, math.pi, **finite)),
            draw(st.floats(0.05, 0.8, **finite)),
        ]
    )


@st.composite
def near_pair(draw):
    """Square b put next to a random face of square a: small gaps, slides and misalignments."""
    a = draw(square())
    hb = draw(st.floats(0.05, 0.8, **finite))
    face = draw(st.integers(0, 3))
    k = a[2] + face * math.pi / 2
    n = np.array([math.cos(k), math.sin(k)])
    t = np.array([-n[1], n[0]])
    along = a[3] + hb + draw(st.floats(-0.1, 0.25, **finite))
    slide = draw(st.floats(-(a[3] + hb) * 1.1, (a[3] + hb) * 1.1, **finite))
    turn = draw(st.integers(0, 3)) * math.pi / 2 + draw(st.floats(-0.5, 0.5, **finite))
    b = np.array([*(a[:2] + along * n + slide * t), a[2] + turn, hb])
    return a, b


def reference_connections(squares, angle_tol, gap_tol, min_overlap):
    """{(i, j): metrics} for every pair the NumPy reference connects; None if a decision is too
    close to a threshold for two floating-point implementations to be expected to agree."""
    found = {}
    for i in range(len(squares)):
        for j in range(i + 1, len(squares)):
            sa, sb = squares[i], squares[j]
            d = sb[:2] - sa[:2]
            local = np.array([d @ [math.cos(sa[2]), math.sin(sa[2])], d @ [-math.sin(sa[2]), math.cos(sa[2])]])
            m = ref.pair_metrics(sa, sb)
            margins = [
                abs(abs(local[0]) - abs(local[1])),  # which face of a is facing b
                abs(m["misalignment"] - angle_tol),
                abs(m["misalignment"] - math.pi / 4),
                abs(m["along"] - (sa[3] + sb[3] - gap_tol)),
                abs(m["distance"] - gap_tol),
                abs(m["overlap"] - min_overlap),
                abs(m["shared"]),  # the facing edges just touching at their ends
                abs(m["snapped_shared"]),  # the same, once snapped
            ]
            if min(margins) < 1e-7:
                return None
            if ref.connects(m, sa, sb, angle_tol, gap_tol, min_overlap):
                found[(i, j)] = m
    return found


def assert_kernel_matches_reference(squares, angle_tol, gap_tol, min_overlap):
    expected = reference_connections(squares, angle_tol, gap_tol, min_overlap)
    assume(expected is not None)
    got = find_connections(squares, angle_tol, gap_tol, min_overlap)
    assert [tuple(p) for p in got.pairs] == sorted(expected)
    for (i, j), pose, gap, overlap in zip(got.pairs, got.poses, got.gaps, got.overlaps):
        m = expected[(int(i), int(j))]
        np.testing.assert_allclose(pose[:2], m["snapped"][:2], atol=1e-9)
        assert math.remainder(pose[2] - m["snapped"][2], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        assert gap == pytest.approx(m["distance"], abs=1e-9)
        assert overlap == pytest.approx(m["overlap"], abs=1e-9)


# an edge of each square on one line, 0.016 apart along it (found by CI): the reference once called
# them crossing
COLLINEAR_EDGES = (
    np.array([0.5, -0.09999999999999999, -1.2364617859559544, 0.05]),
    np.array([0.1310777755423036, -1.050368945235717, 3.4759271944287353, 0.7103492538129696]),
)


@settings(max_examples=2000, deadline=None)
@given(near_pair(), tolerances)
@example(COLLINEAR_EDGES, (0.25, 0.125, 0.0))
@example(COLLINEAR_EDGES, (0.25, 0.015625, 0.0))
def test_near_pairs_match_reference(pair, tol):
    assert_kernel_matches_reference(np.stack(pair), *tol)


@settings(max_examples=1000, deadline=None)
@given(st.lists(square(), min_size=2, max_size=8), tolerances)
def test_random_scenes_match_reference(squares, tol):
    assert_kernel_matches_reference(np.stack(squares), *tol)


@settings(max_examples=500, deadline=None)
@given(st.lists(near_pair(), min_size=1, max_size=4), tolerances)
def test_crowded_scenes_match_reference(pairs, tol):
    assert_kernel_matches_reference(np.concatenate([np.stack(p) for p in pairs]), *tol)


def box2d_distance(sa, sb) -> float:
    """Distance between the two squares' core polygons (without Box2D's skin), by GJK."""
    shape_a = b2.polygonShape(box=(float(sa[3]), float(sa[3])))
    shape_b = b2.polygonShape(box=(float(sb[3]), float(sb[3])))
    ta = b2.transform()
    ta.Set((float(sa[0]), float(sa[1])), float(sa[2]))
    tb = b2.transform()
    tb.Set((float(sb[0]), float(sb[1])), float(sb[2]))
    out = b2.distance(shapeA=shape_a, shapeB=shape_b, transformA=ta, transformB=tb, useRadii=False)
    return out.distance


@settings(max_examples=1500, deadline=None)
@given(st.one_of(near_pair(), st.tuples(square(), square())))
@example(COLLINEAR_EDGES)
def test_distance_matches_box2d(pair):
    sa, sb = pair
    expected = box2d_distance(sa, sb)
    # Box2D computes in float32, and GJK stops within its own tolerance of touching
    assert square_distance(sa, sb) == pytest.approx(expected, abs=2e-5 + 2e-6 * np.abs(sa[:2] - sb[:2]).max())
    assert square_distance(sa, sb) == pytest.approx(ref.distance(sa, sb), abs=1e-9)


@settings(max_examples=500, deadline=None)
@given(near_pair(), tolerances)
def test_snapped_pose_is_flush_and_parallel(pair, tol):
    sa, sb = pair
    got = find_connections(np.stack(pair), *tol)
    for (i, j), pose in zip(got.pairs, got.poses):
        snapped = np.array([*pose, sb[3]])
        assert box2d_distance(sa, snapped) < 2e-5
        assert abs(math.remainder(snapped[2] - sa[2], math.pi / 2)) < 1e-9
        # flush and parallel, so it connects with no tolerance at all (unless the snapped edges
        # share so little that rounding decides)
        if ref.pair_metrics(sa, snapped)["shared"] > 1e-9:
            assert len(find_connections(np.stack([sa, snapped]), 1e-9, 1e-6, 0.0).pairs) == 1


def test_parallel_squares_within_the_gap_connect():
    squares = np.array([[0.0, 0.0, 0.3, 0.5], [0.0, 0.0, 0.3 + 0.02, 0.5]])
    n = np.array([math.cos(0.3), math.sin(0.3)])
    squares[1, :2] = (1.0 + 0.03) * n  # 0.03 apart along a's +x face
    got = find_connections(squares, angle_tol=0.05, gap_tol=0.05, min_overlap=0.5)
    assert [tuple(p) for p in got.pairs] == [(0, 1)]
    np.testing.assert_allclose(got.poses[0], [*(1.0 * n), 0.3], atol=1e-12)
    assert got.overlaps[0] > 0.9


def test_diamond_never_connects():
    # a square turned by 45 degrees, its corner touching the other's face
    squares = np.array([[0.0, 0.0, 0.0, 0.5], [0.5 + 0.5 * math.sqrt(2) + 0.001, 0.0, math.pi / 4, 0.5]])
    assert square_distance(squares[0], squares[1]) == pytest.approx(0.001, abs=1e-9)
    assert len(find_connections(squares, angle_tol=math.pi / 8, gap_tol=0.05, min_overlap=0.0).pairs) == 0


def test_far_or_sliding_past_does_not_connect():
    far = np.array([[0.0, 0.0, 0.0, 0.5], [1.2, 0.0, 0.0, 0.5]])
    assert len(find_connections(far, 0.1, 0.1, 0.5).pairs) == 0
    slid = np.array([[0.0, 0.0, 0.0, 0.5], [1.0, 0.8, 0.0, 0.5]])  # edges share 0.2 of 1.0
    assert len(find_connections(slid, 0.1, 0.1, 0.5).pairs) == 0
    assert len(find_connections(slid, 0.1, 0.1, 0.1).pairs) == 1


def test_squares_meeting_corner_to_corner_never_connect():
    # the case Hypothesis found: b just past a's corner, within the gap, sharing no edge at all
    corner = np.array([[0.0, 0.0, 0.0, 0.53125], [0.65625, 0.625, 0.0, 0.0625]])
    assert len(find_connections(corner, 0.0, 0.125, 0.0).pairs) == 0
    assert len(find_connections(corner, 0.4, 0.15, 0.0).pairs) == 0


def test_a_snap_that_would_end_corner_to_corner_does_not_connect():
    # the cases Hypothesis found: b turned by 0.25, its edge overlapping a's, but the snap (which
    # keeps b's centre's offset along the edge) would put it just past a's corner, or exactly on it
    a = [0.0, 0.0, 0.0, 0.0546875]
    for b in ([0.16796875, 0.109375, 0.25, 0.05078125], [0.109375, 0.109375, 0.25, 0.0546875]):
        pair = np.array([a, b])
        m = ref.pair_metrics(pair[0], pair[1])
        assert m["shared"] > 0 and m["snapped_shared"] < 1e-12
        assert len(find_connections(pair, 0.25, 0.125, 0.0).pairs) == 0


def test_default_tolerances_always_snap_flush():
    # Magnetic Blocks' defaults (10 degrees, half the edge) leave a wide margin: the snap moves each
    # end of b's edge by at most half * (sin 10 + 1 - cos 10) = 0.19 half, against a shared length of
    # at least one half
    rng = np.random.default_rng(0)
    half, tol = BLOCK_HALF, (ANGLE_TOLERANCE, GAP_TOLERANCE, MIN_EDGE_OVERLAP)
    snapped = 0
    for _ in range(2000):
        face, slide = rng.integers(4), rng.uniform(-1.1, 1.1) * 2 * half
        n = np.array([math.cos(face * math.pi / 2), math.sin(face * math.pi / 2)])
        along = 2 * half + rng.uniform(-0.02, GAP_TOLERANCE)
        b = [*(along * n + slide * np.array([-n[1], n[0]])), rng.uniform(-0.2, 0.2), half]
        pair = np.array([[0.0, 0.0, 0.0, half], b])
        for pose in find_connections(pair, *tol).poses:
            assert ref.pair_metrics(pair[0], np.array([*pose, half]))["shared"] >= 0.6 * half
            snapped += 1
    assert snapped > 500  # the layouts above mostly connect


def test_small_block_against_large_one_uses_the_shorter_edge():
    squares = np.array([[0.0, 0.0, 0.0, 1.0], [1.2, 0.3, 0.0, 0.2]])
    got = find_connections(squares, 0.1, 0.05, 1.0)
    assert got.overlaps[0] == pytest.approx(1.0)


def test_empty_and_single():
    for squares in (np.zeros((0, 4)), np.array([[0.0, 0.0, 0.0, 0.5]])):
        got = find_connections(squares, 0.1, 0.1, 0.5)
        assert got.pairs.shape == (0, 2) and got.poses.shape == (0, 3)
        assert got.pairs.dtype == np.int64


@pytest.mark.parametrize(
    "squares, match",
    [
        (np.zeros((3, 3)), "shape"),
        (np.zeros(4), "shape"),
        (np.zeros((2, 4, 1)), "shape"),
        (np.array([[0.0, 0.0, 0.0, np.nan], [1.0, 0.0, 0.0, 0.5]]), "finite"),
        (np.array([[0.0, np.inf, 0.0, 0.5], [1.0, 0.0, 0.0, 0.5]]), "finite"),
        (np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.5]]), "half_size"),
        (np.array([["a", "b", "c", "d"]]), "dtype"),
        (np.array([[1 + 2j, 0, 0, 1]]), "dtype"),
    ],
)
def test_malformed_squares_raise_value_error(squares, match):
    with pytest.raises(ValueError, match=match):
        find_connections(squares, 0.1, 0.1, 0.5)


def test_kernel_itself_rejects_wrong_dtype():
    # the private module is strict; the facade converts other real dtypes to float64
    with pytest.raises(ValueError, match="float64"):
        _magnet.find_connections(np.zeros((2, 4), dtype=np.float32), 0.1, 0.1, 0.5)
    with pytest.raises(ValueError, match="float64"):
        _magnet.find_connections(np.zeros((2, 4), dtype=np.int64), 0.1, 0.1, 0.5)
    squares = np.array([[0.0, 0.0, 0.0, 0.5], [1.0, 0.0, 0.0, 0.5]])
    assert len(find_connections(squares.astype(np.float32), 0.1, 0.1, 0.5).pairs) == 1
    # a strided (non-contiguous) view is read correctly
    wide = np.zeros((2, 8))
    wide[:, ::2] = squares
    assert len(_magnet.find_connections(wide[:, ::2], 0.1, 0.1, 0.5)[0]) == 1


@pytest.mark.parametrize(
    "tol, match",
    [
        ((-0.1, 0.1, 0.5), "angle_tol"),
        ((1.0, 0.1, 0.5), "angle_tol"),
        ((0.1, -0.1, 0.5), "gap_tol"),
        ((0.1, math.nan, 0.5), "gap_tol"),
        ((0.1, 0.1, 1.5), "min_overlap"),
    ],
)
def test_bad_tolerances_raise_value_error(tol, match):
    with pytest.raises(ValueError, match=match):
        find_connections(np.zeros((2, 4)) + [0, 0, 0, 0.5], *tol)
