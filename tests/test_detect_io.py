"""Image files (load_image, detect_file), DetectionError, Detection and draw_overlay."""

from __future__ import annotations

import pickle

import cv2
import numpy as np
import pytest

import rigcal.detect as rd
from rigcal.detect import (
    Detection,
    DetectionError,
    detect_file,
    detect_pattern,
    draw_overlay,
    load_image,
    parse_pattern,
)
from rigcal.detect.render import render_target, similarity_homography

SPEC = parse_pattern("chessboard:9x6:30")


@pytest.fixture(scope="module")
def board_image() -> np.ndarray:
    H = similarity_homography(15, 1.2, (320, 240), (120, 75))
    return render_target(SPEC, H, (640, 480), supersample=2, blur=0.7)


def _assert_one_line_naming(e: pytest.ExceptionInfo, path) -> None:
    text = str(e.value)
    assert type(e.value) is DetectionError and isinstance(e.value, ValueError)
    assert "\n" not in text and "\r" not in text
    assert text.startswith(f"cannot read image {path}: ")


def test_public_names():
    assert set(rd.__all__) == {"PatternSpec", "parse_pattern", "Detection", "detect_pattern", "detect_file",
                               "load_image", "refine_points", "draw_overlay", "DetectionError"}


def test_empty_file(tmp_path):
    p = tmp_path / "empty.png"
    p.write_bytes(b"")
    with pytest.raises(DetectionError) as e:
        load_image(p)
    _assert_one_line_naming(e, p)
    assert "empty file" in str(e.value)
    with pytest.raises(DetectionError):
        detect_file(p, SPEC)


def test_corrupt_and_truncated_files(tmp_path, board_image):
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    with pytest.raises(DetectionError) as e:
        load_image(junk)
    _assert_one_line_naming(e, junk)
    assert "not a decodable image" in str(e.value)
    ok, buf = cv2.imencode(".png", board_image)
    cut = tmp_path / "cut.png"
    cut.write_bytes(buf.tobytes()[:200])
    with pytest.raises(DetectionError) as e:
        detect_file(cut, SPEC)
    _assert_one_line_naming(e, cut)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(DetectionError) as e:
        load_image(tmp_path / "nope.png")
    _assert_one_line_naming(e, tmp_path / "nope.png")
    assert "no such file" in str(e.value)
    with pytest.raises(DetectionError) as e:
        load_image(tmp_path)
    assert "is a directory" in str(e.value)


def test_detection_error_pickles():
    e = DetectionError("cannot read image a.png: empty file (0 bytes)", "a.png")
    back = pickle.loads(pickle.dumps(e))
    assert type(back) is DetectionError and str(back) == str(e) and back.path == "a.png"


def test_files_8_and_16_bit_gray_and_colour(tmp_path, board_image):
    p8, p16, pc = tmp_path / "b8.png", tmp_path / "b16.png", tmp_path / "bc.png"
    cv2.imwrite(str(p8), board_image)
    cv2.imwrite(str(p16), board_image.astype(np.uint16) * 16)       # 12-bit data in 16 bits
    cv2.imwrite(str(pc), cv2.cvtColor(board_image, cv2.COLOR_GRAY2BGR))
    g8, g16, gc = load_image(p8), load_image(p16), load_image(pc)
    assert g8.dtype == np.uint8 and g8.shape == (480, 640)
    assert g16.dtype == np.uint16 and g16.max() > 255
    assert gc.dtype == np.uint8 and gc.ndim == 2
    d8, d16 = detect_file(p8, SPEC), detect_file(p16, "chessboard:9x6:30")
    assert d8.n_points == d16.n_points == 54
    assert np.abs(d8.image_points - d16.image_points).max() < 0.02
    assert d8.image_size == (640, 480)


def test_detection_validates_lengths():
    with pytest.raises(ValueError, match="one image and one object point per id"):
        Detection((10, 10), np.arange(3), np.zeros((2, 2)), np.zeros((3, 3)))
    d = Detection((10, 10), [1, 2], [[0, 0], [1, 1]], [[0, 0, 0], [1, 0, 0]])
    assert d.found and d.point_ids.dtype == np.int64 and d.image_points.dtype == np.float64


def test_overlay_marks_points_numbers_and_caption(board_image, tmp_path):
    d = detect_pattern(board_image, SPEC)
    out = draw_overlay(board_image, d, SPEC)
    assert out.shape == (480, 640, 3) and out.dtype == np.uint8
    assert out is not board_image
    # coloured marks (the input is gray: any pixel with distinct channels was drawn)
    spread = out.max(axis=2).astype(int) - out.min(axis=2)
    u, v = np.round(d.image_points[0]).astype(int)
    assert spread[v - 8:v + 9, u - 8:u + 9].max() > 100
    # the caption box darkens the top-left corner and carries green text
    assert out[2:20, 2:200].mean() < board_image[2:20, 2:200].mean()
    assert (out[:40, :300, 1].astype(int) - out[:40, :300, 2] > 80).any()
    cv2.imwrite(str(tmp_path / "overlay.png"), out)


def test_overlay_of_a_failed_detection_and_other_inputs(board_image):
    miss = detect_pattern(board_image, parse_pattern("chessboard:7x5:30"))
    out = draw_overlay(board_image, miss)
    assert out.shape == (480, 640, 3)
    # red caption text for a miss
    assert (out[:60, :, 2].astype(int) - out[:60, :, 1] > 80).any()
    d = detect_pattern(board_image, SPEC)
    bgr = cv2.cvtColor(board_image, cv2.COLOR_GRAY2BGR)
    assert draw_overlay(bgr, d).shape == (480, 640, 3)
    assert draw_overlay(board_image.astype(np.uint16) * 256, d, SPEC).dtype == np.uint8
    np.testing.assert_array_equal(bgr, cv2.cvtColor(board_image, cv2.COLOR_GRAY2BGR))  # input untouched
