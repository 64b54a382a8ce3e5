"""The classical calibration methods beside rigcal's Stage 1 (Zhang + maximum-likelihood bundle adjustment).

* :mod:`.dlt` — the Direct Linear Transformation of one camera from >= 6 non-coplanar 3-D/2-D points,
  its RQ decomposition and its refinement with distortion;
* :mod:`.tsai` — Tsai's radial-alignment method (1987) from one coplanar or non-coplanar point set and
  the camera's sensor data;
* :mod:`.compare` — the three methods on the same data, one table (``rigcal compare-methods``);
* :mod:`.volumetric` — a rig calibrated from robot-carried 3-D points, one CSV per camera
  (``rigcal volumetric``), and the stereo reconstruction of new points;
* :mod:`.design` — the choice of the calibration point set, predicted and simulated (``rigcal design``);
* :mod:`.undistortion` — an undistortion model fitted to a dot grid, and the undistorted images
  (``rigcal fit-undistortion``, ``rigcal undistort``).

docs/classical.md says when to use which.
"""
