"""Monte Carlo propagation of calibration uncertainty (seed 001): scenarios, the camera-projector
pipelines, the engine on Dask, statistics and first-order propagation.  docs/montecarlo.md."""
