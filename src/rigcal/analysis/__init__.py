"""What a calibration is worth: projection uncertainty, model differencing, cross-validation, the
Cramér–Rao bound and model refits.

* :mod:`.uncertainty` — projection std over the image (camera frame, or mrcal's boards frame).
* :mod:`.diff` — the projection difference of two models after the implied rotation.
* :mod:`.crossvalidate` — even against odd stations.
* :mod:`.crb` — the Cramér–Rao covariance of a simulated scene (benchmarks, tests).
* :mod:`.refit` — one model's best fit in another set of distortion terms (what exporters need).

These sit above ``calib`` and ``solve`` and below ``io``'s writers, ``report`` and ``cli``.
"""
