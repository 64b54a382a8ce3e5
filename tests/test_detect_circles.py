"""Circle grids on synthetic images: centres, projection bias, right-handed ids, big origin dot, guards."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from rigcal.detect import detect_pattern, parse_pattern, refine_points
from rigcal.detect.circle_centres import refine_circle_centres
from rigcal.detect.circles import finish_grid, grid_continues, off_lattice
from rigcal.detect.ellipse_bias import (
    apply_homography,
    correct_projection_bias,
    ellipse_centre_bias,
    homography_jacobian_det,
)
from rigcal.detect.grid_order import candidate_orders
from rigcal.detect.image import to_float
from rigcal.detect.render import pinhole_homography, render_target, similarity_homography
from rigcal.detect.subpix import nearest_neighbour_distance
from rigcal.geometry import homography_dlt, matrix_from_rotvec

K = np.array([[800.0, 0, 319.5], [0, 800.0, 239.5], [0, 0, 1]])
SIZE = (640, 480)


def _tilted(spec, tilt_deg: float, spin_deg: float, tilt_axis_deg: float = 30.0, fill: float = 330.0):
    """Homography of the target centred in view, tilted about an in-plane axis, spun in its plane."""
    _, xyz = spec.object_points()
    a = np.deg2rad(tilt_axis_deg)
    R = matrix_from_rotvec(np.array([np.cos(a), np.sin(a), 0.0]) * np.deg2rad(tilt_deg)) @ \
        matrix_from_rotvec([0, 0, np.deg2rad(spin_deg)])
    extent = np.ptp(xyz[:, :2], axis=0).max() * 1.42
    t = np.array([0, 0, extent * K[0, 0] / fill]) - R @ xyz.mean(axis=0)
    return pinhole_homography(K, R, t)


def _handedness(d) -> float:
    H = homography_dlt(d.object_points[:, :2], d.image_points)
    return float(np.median(homography_jacobian_det(H, d.object_points[:, :2])))


def _matched_error(H, spec, points):
    """Distance of each point to the nearest true centre (for grids whose ids are ambiguous)."""
    _, xyz = spec.object_points()
    d, _ = cKDTree(apply_homography(H, xyz[:, :2])).query(points)
    return d


# ---------------------------------------------------------------------------- accuracy + bias

def test_asymmetric_grid_ids_and_bias_corrected_centres():
    spec = parse_pattern("acircles:4x11:10")
    for k, (tilt, spin) in enumerate([(0, 10), (40, 200)]):
        H = _tilted(spec, tilt, spin)
        img = render_target(spec, H, SIZE, radius=4.5, blur=0.7, noise=0.01, seed=k)
        d = detect_pattern(img, spec)
        assert d.n_points == 44 and d.message == ""
        truth = apply_homography(H, d.object_points[:, :2])
        err = np.linalg.norm(d.image_points - truth, axis=1)   # ids are unique for 11 rows
        assert err.mean() < 0.03 and err.max() < 0.08
        if tilt:
            # the uncorrected ellipse centres are off by the perspective bias (Heikkilae 2000)
            raw = detect_pattern(img, spec, refine=False)
            assert np.linalg.norm(raw.image_points - truth, axis=1).mean() > 0.06


def test_symmetric_grid_is_right_handed_at_every_rotation():
    """OpenCV returns some symmetric grids mirrored (e.g. at 90 degrees); we never do."""
    spec = parse_pattern("circles:7x5:20")
    for spin in (0, 90, 230, 300):
        H = _tilted(spec, 25, spin)
        img = render_target(spec, H, SIZE, radius=5, blur=0.7)
        d = detect_pattern(img, spec)
        assert d.n_points == 35
        assert _handedness(d) > 0
        truth = apply_homography(H, d.object_points[:, :2])
        same = np.abs(d.image_points - truth).max() < 0.1
        half_turn = np.abs(d.image_points[::-1] - truth).max() < 0.1  # the symmetric ambiguity
        assert same or half_turn
        assert _matched_error(H, spec, d.image_points).max() < 0.08


def test_even_row_asymmetric_grid_gets_a_consistent_order():
    """OpenCV swaps rows in pairs for even-row asymmetric grids at some rotations; we repair it."""
    spec = parse_pattern("acircles:4x10:10")
    for spin in (0, 150):
        H = _tilted(spec, 10, spin)
        img = render_target(spec, H, SIZE, radius=4.5, blur=0.7)
        d = detect_pattern(img, spec)
        assert d.n_points == 40
        truth = apply_homography(H, d.object_points[:, :2])
        same = np.abs(d.image_points - truth).max() < 0.1
        half_turn = np.abs(d.image_points[::-1] - truth).max() < 0.1
        assert same or half_turn
        assert _handedness(d) > 0


def test_big_origin_dot_gets_id_zero_in_every_orientation():
    spec = parse_pattern("circles:10x10:25.4")
    for spin in (0, 100, 190, 280):
        H = _tilted(spec, 30, spin, tilt_axis_deg=spin / 3)
        img = render_target(spec, H, SIZE, radius=5, big_dot=0, big_radius=10, blur=0.8)
        d = detect_pattern(img, spec)
        assert d.n_points == 100 and d.message == ""
        truth = apply_homography(H, d.object_points[:, :2])
        assert np.linalg.norm(d.image_points - truth, axis=1).max() < 0.08   # ids = truth


def test_big_dot_at_another_corner_is_moved_to_id_zero():
    """The same printed target, with the big dot at (truth) id 9: ids are rotated so it becomes 0."""
    spec = parse_pattern("circles:10x10:25.4")
    H = _tilted(spec, 20, 40)
    img = render_target(spec, H, SIZE, radius=5, big_dot=9, big_radius=10, blur=0.8)
    d = detect_pattern(img, spec)
    assert d.n_points == 100
    _, xyz = spec.object_points()
    truth = apply_homography(H, xyz[:, :2])
    assert np.linalg.norm(d.image_points[0] - truth[9]) < 0.1
    assert _handedness(d) > 0


def test_light_dots_on_dark_background():
    spec = parse_pattern("circles:6x4:20")
    H = _tilted(spec, 15, 20)
    img = 255 - render_target(spec, H, SIZE, radius=5, blur=0.7)
    d = detect_pattern(img, spec)
    assert d.n_points == 24
    assert _matched_error(H, spec, d.image_points).max() < 0.08


def test_sixteen_bit_circles():
    spec = parse_pattern("acircles:4x11:10")
    H = _tilted(spec, 20, 30)
    f = render_target(spec, H, SIZE, radius=4.5, blur=0.7, dtype=np.float32)
    d = detect_pattern(np.round(f * 65535).astype(np.uint16), spec)
    assert d.n_points == 44
    assert np.linalg.norm(d.image_points - apply_homography(H, d.object_points[:, :2]), axis=1).max() < 0.08


def test_no_grid_and_wrong_size_give_zero_points_with_a_message():
    spec = parse_pattern("circles:7x5:20")
    blank = np.full((480, 640), 200, np.uint8)
    d = detect_pattern(blank, spec)
    assert not d.found and "no 7x5 symmetric circle grid" in d.message
    img = render_target(spec, _tilted(spec, 10, 0), SIZE, radius=5, blur=0.7)
    d = detect_pattern(img, parse_pattern("circles:8x5:20"))
    assert not d.found and d.message


def test_part_of_a_larger_grid_is_not_taken_for_the_target():
    """findCirclesGrid returns a 10x9 part of a 10x10 grid; we refuse it."""
    big = parse_pattern("circles:10x10:20")
    img = render_target(big, _tilted(big, 15, 5), SIZE, radius=5, blur=0.7)
    assert detect_pattern(img, big).n_points == 100
    for smaller in ("circles:10x9:20", "circles:9x10:20", "circles:6x5:20"):
        d = detect_pattern(img, parse_pattern(smaller))
        assert not d.found and d.message, smaller


def test_grid_continues_names_the_side_with_more_dots():
    big = parse_pattern("circles:10x10:20")
    H = _tilted(big, 15, 5)
    img = render_target(big, H, SIZE, radius=5, blur=0.7)
    _, xyz = big.object_points()
    pts = apply_homography(H, xyz[:, :2]).reshape(10, 10, 2)
    area = _dot_area(img, pts)
    assert grid_continues(img, to_float(img), pts.reshape(-1, 2), np.full(100, area), big, True) == ""
    rows9 = pts[:9].reshape(-1, 2)
    assert grid_continues(img, to_float(img), rows9, np.full(90, area), parse_pattern("circles:10x9:20"),
                          True) == "last row"
    cols8 = pts[:, 1:9].reshape(-1, 2)
    assert grid_continues(img, to_float(img), cols8, np.full(80, area), parse_pattern("circles:8x10:20"),
                          True) == "first column"


def _dot_area(img, pts):
    _, area, _ = refine_circle_centres(img, to_float(img), pts.reshape(-1, 2)[:5], 20.0, True)
    return float(np.median(area))


# ---------------------------------------------------------------------------- building blocks

def test_weighted_centroid_of_a_blurred_dot():
    spec = parse_pattern("circles:3x3:30")
    H = similarity_homography(0, 1.0, (320.3, 240.6), (30, 30))
    img = render_target(spec, H, SIZE, radius=6, blur=1.0)
    truth = apply_homography(H, spec.object_points()[1][:, :2])
    start = truth + 0.8
    got, area, ok = refine_circle_centres(img, to_float(img), start, 30.0, dark=True)
    assert ok.all()
    assert np.abs(got - truth).max() < 0.02
    np.testing.assert_allclose(area, np.pi * 36, rtol=0.03)


def test_ellipse_centre_bias_matches_a_dense_outline():
    """The conic formula against the mean of many projected outline points' extreme extents."""
    H = _tilted(parse_pattern("circles:5x5:20"), 45, 10)
    centre, radius = np.array([[10.0, 30.0]]), np.array([6.0])
    phi = np.linspace(0, 2 * np.pi, 20001)[:-1]
    outline = apply_homography(H, centre + radius[:, None] * np.c_[np.cos(phi), np.sin(phi)])
    # centre of the image ellipse = midpoint of its extreme u and v extents
    mid = np.array([(outline[:, 0].min() + outline[:, 0].max()) / 2, (outline[:, 1].min() + outline[:, 1].max()) / 2])
    bias = ellipse_centre_bias(H, centre, radius)
    np.testing.assert_allclose(apply_homography(H, centre)[0] + bias[0], mid, atol=2e-4)
    assert np.linalg.norm(bias) > 0.05


def test_bias_correction_recovers_projected_centres():
    spec = parse_pattern("circles:5x4:20")
    H = _tilted(spec, 50, 0)
    _, xyz = spec.object_points()
    r = np.full(20, 7.0)
    ellipse_centres = apply_homography(H, xyz[:, :2]) + ellipse_centre_bias(H, xyz[:, :2], r)
    areas = np.pi * r ** 2 * np.abs(homography_jacobian_det(H, xyz[:, :2]))
    got = correct_projection_bias(ellipse_centres, areas, xyz[:, :2])
    assert np.abs(got - apply_homography(H, xyz[:, :2])).max() < 0.01


def test_candidate_orders_are_permutations():
    for cols, rows, swaps in ((7, 5, False), (6, 6, False), (4, 10, True)):
        cands = candidate_orders(cols, rows, swaps)
        assert len({c.tobytes() for c in cands}) == len(cands)
        for c in cands:
            assert sorted(c.tolist()) == list(range(cols * rows))
    assert len(candidate_orders(7, 5, False)) == 4 and len(candidate_orders(6, 6, False)) == 8


def test_off_lattice_flags_a_displaced_point():
    spec = parse_pattern("circles:6x5:20")
    _, xyz = spec.object_points()
    pts = apply_homography(_tilted(spec, 30, 20), xyz[:, :2])
    assert off_lattice(pts, spec).size == 0
    moved = pts.copy()
    moved[14] += 0.5 * nearest_neighbour_distance(pts)[14]
    assert 14 in off_lattice(moved, spec)


def test_false_blob_in_the_grid_is_rejected():
    """A grid whose point 8 is a stray blob half a spacing away is refused, not silently used."""
    spec = parse_pattern("circles:6x5:20")
    H = _tilted(spec, 20, 10)
    img = render_target(spec, H, SIZE, radius=5, blur=0.7)
    _, xyz = spec.object_points()
    raw = apply_homography(H, xyz[:, :2])
    stray = raw[8] + 0.5 * (raw[9] - raw[8]) + 0.5 * (raw[14] - raw[8])
    u, v = np.round(stray).astype(int)
    img[v - 3:v + 4, u - 3:u + 4] = 30
    raw[8] = stray
    got = finish_grid(img, to_float(img), raw, spec, True, True, SIZE)
    assert isinstance(got, str) and "rejected" in got


def test_refine_points_for_circles_with_and_without_bias_correction():
    spec = parse_pattern("acircles:4x11:10")
    H = _tilted(spec, 45, 0)
    img = render_target(spec, H, SIZE, radius=4.5, blur=0.7)
    _, xyz = spec.object_points()
    truth = apply_homography(H, xyz[:, :2])
    start = truth + np.random.default_rng(1).uniform(-1, 1, truth.shape)
    plain = refine_points(img, start, spec)
    corrected = refine_points(img, start, spec, object_points=xyz)
    assert np.linalg.norm(corrected - truth, axis=1).max() < 0.06
    assert np.linalg.norm(plain - truth, axis=1).mean() > np.linalg.norm(corrected - truth, axis=1).mean() + 0.03
    with pytest.raises(ValueError, match="object points"):
        refine_points(img, start, spec, object_points=xyz[:5])
    bumpy = xyz.copy()
    bumpy[0, 2] = 3.0        # not a plane: no homography model, the correction is skipped
    np.testing.assert_allclose(refine_points(img, start, spec, object_points=bumpy), plain)
