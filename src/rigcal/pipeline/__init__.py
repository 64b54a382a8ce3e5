"""Jobs over many images or files, in memory: image sets -> detections -> :class:`~rigcal.dataset.Dataset`
-> calibration, fanned out on Dask where the work is per image.

* :mod:`.images` — grouping image files into stations and cameras (CalLab names, camera globs).
* :mod:`.batch` — the Dask fan-out (in-process, a local cluster, or a scheduler address).
* :mod:`.tasks` — the per-image work that travels to the workers (detect, refine).
* :mod:`.detection` — images -> a Dataset and a per-image report; ``.pts`` files only when asked.
* :mod:`.refinement` — the points of ``.pts`` files refined against their images.
* :mod:`.jobs` — whole jobs as library calls: read, calibrate, hand-eye, write the outputs.

The pipeline sits above the algorithms (``calib``, ``handeye``, ``detect``) and ``io``; only ``cli``
and the public façade import it.
"""
