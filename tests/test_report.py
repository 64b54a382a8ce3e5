"""The HTML report: self-contained, complete, honest about what it leaves out; opens cleanly in Chromium."""

from __future__ import annotations

import base64
import html
import json
import re
import shutil
import subprocess

import cv2
import numpy as np
import pytest

from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.cli.demo import CAMERA_GLOBS, OPENCV_MODEL, PATTERN
from rigcal.data import opencv_left_right_path
from rigcal.handeye.calibrate import HandEyeOptions, calibrate_handeye
from rigcal.pipeline.jobs import calibrate_images, check_model_fit, stage1_options
from rigcal.report.html import SECTIONS, Report, render_report, section_summary, section_uncertainty, write_report
from rigcal.result import ModelSet
from rigcal.simulate import simulate_scene

ALL_IDS = [sid for sid, _ in SECTIONS]
DATA_IDS = ["modelcheck", "residuals", "histogram", "stations", "outliers", "coverage"]
MODEL_IDS = ["summary", "distortion", "uncertainty", "settings"]


@pytest.fixture(scope="module")
def demo_cal():
    """The bundled demo data (OpenCV's stereo chessboard images), calibrated as `rigcal demo` does."""
    cal, _ = calibrate_images([opencv_left_right_path()], PATTERN, stage1_options(OPENCV_MODEL), CAMERA_GLOBS,
                              workers=1, progress=False)
    assert cal.solver.converged and cal.dropped
    check_model_fit(cal)
    return cal


@pytest.fixture(scope="module")
def demo_report(demo_cal, tmp_path_factory):
    return write_report(demo_cal, tmp_path_factory.mktemp("report") / "demo.html")


def section_ids(text):
    return re.findall(r'<section id="([^"]+)"><h2>', text)


def omitted_ids(text):
    return re.findall(r'<p class="omitted" id="omitted-([^"]+)">', text)


@pytest.mark.slow
def test_demo_report_is_self_contained_small_and_complete(demo_report):
    text = demo_report.read_text(encoding="utf-8")
    size = demo_report.stat().st_size
    assert size < 5e6, f"{size / 1e6:.2f} MB"
    # no network: every src and href is inline data or a fragment link; no external script or style sheet
    refs = re.findall(r'\b(?:src|href)\s*=\s*"([^"]*)"', text, flags=re.I)
    assert refs and all(r.startswith(("data:image/png;base64,", "#")) for r in refs), \
        [r[:40] for r in refs if not r.startswith(("data:", "#"))]
    assert not re.search(r"""(?:src|href)\s*=\s*["']?(?:https?:)?//""", text, flags=re.I)
    assert "<link" not in text and "@import" not in text and "<script" not in text.lower()
    # every section but the hand-eye one (no robot here), in order, each with its heading
    assert section_ids(text) == [s for s in ALL_IDS if s != "handeye"]
    assert omitted_ids(text) == ["handeye"]
    # every image is a PNG that decodes
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', text)
    assert len(images) == 2 * 6 + 2          # 6 per-camera figures, the station bars, the 3-D view
    for b64 in images:
        im = cv2.imdecode(np.frombuffer(base64.b64decode(b64), np.uint8), cv2.IMREAD_COLOR)
        assert im is not None and im.shape[0] > 100 and im.shape[1] > 100 and im.std() > 5
    # the numbers a reader looks for
    for word in ("fx", "k1", "RMS residual", "converged", "times</strong> their length", "Rayleigh", "chi-square",
                 "median depth", "opencv", "numpy", "python", "stage1_seconds", "reject_k"):
        assert word in text, word
    # the stations are named by the images' keys (left07.jpg, right07.jpg: 07), never renumbered
    named = re.findall(r"<tr><td>(\d\d)</td>", text)
    assert len(named) >= 10 and set(named) <= {f"{i:02d}" for i in range(1, 15)} and "shot7" not in text
    # the only warnings are the model check's (these images' residuals are structured over the board)
    warnings = re.findall(r'<p class="warning"><strong>Warning:</strong>(.*?)</p>', text)
    assert all("model check" in w.lower() or "not adequate" in w.lower() for w in warnings), warnings


@pytest.mark.slow
def test_not_converged_is_a_visible_warning(demo_cal):
    cal = demo_cal
    saved = cal.solver.converged, cal.solver.termination
    try:
        cal.solver.converged, cal.solver.termination = False, "max iterations"
        summary = section_summary(Report.of(cal))
    finally:
        cal.solver.converged, cal.solver.termination = saved
    assert '<p class="warning">' in summary and "max iterations" in summary and "iteration limit" in summary


@pytest.mark.slow
def test_report_of_an_imported_model_leaves_out_the_data_sections(demo_cal, tmp_path):
    m = ModelSet(cameras=list(demo_cal.cameras), camera_names=list(demo_cal.camera_names),
                 T_cam_cam0=list(demo_cal.T_cam_cam0),
                 covariances=[demo_cal.camera_covariance(c) for c in range(2)], source="stereo.yaml", format="opencv")
    text = write_report(m, tmp_path / "imported.html").read_text(encoding="utf-8")
    assert section_ids(text) == ["summary", "distortion", "uncertainty", "rig", "settings"]
    assert omitted_ids(text) == DATA_IDS + ["handeye"]
    for sid in DATA_IDS:
        note = re.search(rf'id="omitted-{sid}">(.*?)</p>', text).group(1)
        assert "left out" in note and "no observations" in note
    assert "1000 length units" in text           # the stated default distance without station poses
    assert "0.1.0" in text and "stereo.yaml" in text
    # no covariance: the uncertainty map goes too, saying why; one camera: no 3-D view
    bare = ModelSet(cameras=[demo_cal.cameras[0]], camera_names=["left"], T_cam_cam0=[np.eye(4)], format="ros")
    text = render_report(bare)
    assert section_ids(text) == ["summary", "distortion", "settings"]
    assert "no parameter covariance" in re.search(r'id="omitted-uncertainty">(.*?)</p>', text).group(1)
    assert "nothing to place in 3-D" in text
    # a ModelSet that carries its calibration is reported as the calibration
    assert Report.of(ModelSet.from_calibration(demo_cal)).cal is demo_cal


@pytest.mark.slow
def test_explicit_distance_is_used_and_stated(demo_cal):
    part = section_uncertainty(Report.of(demo_cal, distance=2500.0))
    assert part.count("distance 2500 (as asked)") == 2
    with pytest.raises(ValueError):
        render_report(demo_cal, distance=-1.0)


def test_handeye_section_for_a_robot_calibration(tmp_path):
    ds, _ = simulate_scene(n_stations=10, robot=True, tcp_sigma_mm=0.5, tcp_sigma_deg=0.05, grid=(8, 6), seed=5)
    cal = calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5"), reject=False))
    cal.handeye = calibrate_handeye(cal, HandEyeOptions(solver="lm"))
    text = write_report(cal, tmp_path / "he.html").read_text(encoding="utf-8")
    assert "handeye" in section_ids(text) and "outliers" in omitted_ids(text)   # reject=False: said so
    assert "outlier rejection was off" in text
    he = text.split('<section id="handeye">')[1].split("</section>")[0]
    for word in ("eye-in-hand", "optimal", "converged", "T_tcp_cam0", "T_world_object", "sigma_t", "sigma_r",
                 "Stage 3", "translation error", "rotation error", "Maxwell", "shot9"):
        assert word in he, word
    assert he.count("<img") == 1 and "<tr>" in he


@pytest.mark.slow
def test_existing_report_is_not_replaced_without_overwrite(demo_cal, tmp_path):
    out = tmp_path / "r.html"
    out.write_text("precious")
    with pytest.raises(FileExistsError, match="exists"):
        write_report(demo_cal, out)
    assert out.read_text() == "precious"
    small = ModelSet(cameras=[demo_cal.cameras[0]], camera_names=["left"], T_cam_cam0=[np.eye(4)])
    write_report(small, out, overwrite=True)
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.slow
def test_report_command(rigcal_process, demo_cal, tmp_path):
    src = demo_cal.save_json(tmp_path / "stereo.json")

    def rigcal(*args):
        return rigcal_process("report", *args, columns=200)
    r = rigcal(src, "-o", tmp_path / "r.html", "--distance", "800")
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and "distance 800 (as asked)" in (tmp_path / "r.html").read_text(encoding="utf-8")
    r = rigcal(src, "-o", tmp_path / "r.html")
    assert r.returncode == 2 and "exists" in r.stderr and "--overwrite" in r.stderr
    r = rigcal(tmp_path / "missing.json", "-o", tmp_path / "m.html")
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr
    (tmp_path / "bad.json").write_text("{}")
    r = rigcal(tmp_path / "bad.json")
    assert r.returncode == 2 and "bad.json" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "bad.html").exists()


@pytest.mark.slow
def test_report_command_on_another_tools_model(rigcal_process, tmp_path):
    """An OpenCV calibration file (as cv2.FileStorage writes it) through `rigcal report`: cameras only."""
    path = tmp_path / "camera.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", np.array([[533.7, 0, 341.7], [0, 533.6, 235.1], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.array([[-0.2825, 0.0372, 0.00103, -0.00018, 0.1468]]))
    fs.release()
    r = rigcal_process("report", path, "-o", tmp_path / "cv.html", columns=200)
    assert r.returncode == 0, r.stderr
    text = (tmp_path / "cv.html").read_text(encoding="utf-8")
    assert section_ids(text) == ["summary", "distortion", "settings"]
    assert set(omitted_ids(text)) == set(DATA_IDS) | {"uncertainty", "rig", "handeye"}
    assert "533.7" in text and "opencv" in text


# --------------------------------------------------------------------------------------------
# acceptance (d): the demo report in headless Chromium
# --------------------------------------------------------------------------------------------

#: test-only probe, injected into a copy of the report: records script errors and failed resources,
#: then on load writes the image status and each section's box into an attribute of <html>
PROBE = """<script>
window.__errors = [];
window.addEventListener("error", function (e) {
  window.__errors.push(e.message || ("failed to load " + (e.target && (e.target.alt || e.target.tagName))));
}, true);
(function () { var orig = console.error; console.error = function () {
  window.__errors.push("console.error: " + [].slice.call(arguments).join(" ")); orig.apply(console, arguments); }; })();
window.addEventListener("load", function () {
  var imgs = [].slice.call(document.images);
  var box = function (el) { var r = el.getBoundingClientRect();
    return {top: r.top + window.scrollY, left: r.left, width: r.width, height: r.height}; };
  var out = {
    errors: window.__errors,
    images: imgs.map(function (i) { var b = box(i); b.alt = i.alt; b.ok = i.complete && i.naturalWidth > 0;
                                     b.natural = i.naturalWidth; return b; }),
    sections: [].slice.call(document.querySelectorAll("section")).map(function (s) {
      var b = box(s); b.id = s.id; return b; }),
    height: document.documentElement.scrollHeight, width: document.documentElement.scrollWidth};
  document.documentElement.setAttribute("data-probe", JSON.stringify(out));
});
</script>"""

WIDTH = 1280


def _chromium():
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _run_chromium(exe, profile, *args):
    cmd = [exe, "--headless=new", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-first-run",
           "--disable-extensions", "--mute-audio", f"--user-data-dir={profile}", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


@pytest.mark.slow
@pytest.mark.skipif(_chromium() is None, reason="chromium is not installed (apt-get install chromium): "
                                                 "the headless-browser check of the report is skipped")
def test_demo_report_opens_in_headless_chromium_without_errors_and_shows_every_section(demo_report, tmp_path):
    exe = _chromium()
    text = demo_report.read_text(encoding="utf-8")
    # 1. the probe copy: errors, image decoding, layout (same width as the screenshot)
    probe_file = tmp_path / "probe.html"
    probe_file.write_text(text.replace("<head>", "<head>" + PROBE, 1), encoding="utf-8")
    r = _run_chromium(exe, tmp_path / "profile1", f"--window-size={WIDTH},1000", "--dump-dom",
                      probe_file.as_uri())
    m = re.search(r'<html[^>]*\bdata-probe="([^"]*)"', r.stdout)
    assert m, f"the probe did not run (chromium exit {r.returncode}): {r.stderr[-2000:]}"
    probe = json.loads(html.unescape(m.group(1)))
    assert probe["errors"] == []
    assert len(probe["images"]) == text.count("<img ") and probe["images"]
    assert all(i["ok"] and i["natural"] > 0 for i in probe["images"]), [i["alt"] for i in probe["images"]
                                                                        if not i["ok"]]
    assert [s["id"] for s in probe["sections"]] == section_ids(text)
    assert probe["width"] <= WIDTH, "the page scrolls sideways"
    height = int(probe["height"])
    # 2. the real report, full page: no console message at all, a screenshot of the whole height
    shot = tmp_path / "report.png"
    r = _run_chromium(exe, tmp_path / "profile2", f"--window-size={WIDTH},{height}", f"--screenshot={shot}",
                      "--enable-logging=stderr", "--v=0", demo_report.as_uri())
    console = [line for line in r.stderr.splitlines() if "CONSOLE" in line or "Uncaught" in line]
    assert console == []
    im = cv2.imread(str(shot), cv2.IMREAD_GRAYSCALE)
    assert im is not None and im.shape == (height, WIDTH)
    # 3. every section's band is drawn: its heading and text, and (where it has them) its figures
    for s in probe["sections"]:
        top, bottom = int(s["top"]), int(s["top"] + s["height"])
        band = im[top:bottom]
        assert bottom - top > 60 and bottom <= height, s
        assert band.std() > 20 and np.mean(band < 200) > 0.01, f"section {s['id']} looks blank"
        body = im[top + 45:bottom]                       # below the <h2>
        assert np.mean(body < 200) > 0.005, f"section {s['id']} has nothing below its heading"
    for i in probe["images"]:
        y0, x0 = int(i["top"]) + 2, int(i["left"]) + 2
        patch = im[y0:y0 + int(i["height"]) - 4, x0:x0 + int(i["width"]) - 4]
        assert patch.size and patch.std() > 10 and np.mean(patch < 128) > 0.005, f"image {i['alt']!r} blank"
