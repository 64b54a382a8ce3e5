"""Camera-projector systems (seed 001): the projector as an inverse camera, calibrated through a
calibrated camera by DLT or jointly with it by maximum likelihood (:mod:`.calibrate`)."""
