"""CalDe, the detection stage: image -> target points (chessboard, circle grids, ChArUco).

OpenCV does the image-level detection; rigcal adds the subpixel refinement, a consistent and
right-handed point order, guards against false detections and the overlays. Conventions
(DESIGN.md section 2): pixel (0, 0) is the centre of the upper-left pixel, image size is
(width, height), point ids index ``PatternSpec.object_points()``.

Modules: :mod:`.patterns` (spec strings, object points), :mod:`.image` (reading files),
:mod:`.chessboard`, :mod:`.circles`, :mod:`.charuco` (the detectors), :mod:`.subpix`,
:mod:`.circle_centres`, :mod:`.ellipse_bias` (refinement), :mod:`.grid_order` (circle grid ids),
:mod:`.overlay` (pictures), :mod:`.render` (synthetic target images), :mod:`.api` (entry points).
"""

from rigcal.detect.api import detect_file, detect_pattern, refine_points
from rigcal.detect.detection import Detection
from rigcal.detect.errors import DetectionError
from rigcal.detect.image import load_image
from rigcal.detect.overlay import draw_overlay
from rigcal.detect.patterns import PatternSpec, parse_pattern

__all__ = ["PatternSpec", "parse_pattern", "Detection", "detect_pattern", "detect_file", "load_image",
           "refine_points", "draw_overlay", "DetectionError"]
