"""Pan-tilt camera heads (seed 004): the Denavit-Hartenberg model (:mod:`.model`), calibration from one
unknown point (:mod:`.calibrate`), planning and the simulated head (:mod:`.plan`), triangulation
(:mod:`.triangulate`) and the report (:mod:`.report`).  docs/pantilt.md."""
