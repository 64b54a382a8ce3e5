"""Synthetic scenes with ground truth (cameras, targets, rigs, robots, noise): :mod:`.scene`.

Wave-2 simulators (pan-tilt heads, projectors, tracked targets) land here beside it.
"""

from rigcal.simulate.scene import (
                                   SceneTruth,
                                   camera_names_for,
                                   default_camera,
                                   monotonic_mask,
                                   simulate_scene,
                                   target_points,
                                   visible_mask,
                                   write_scene,
)

__all__ = ["SceneTruth", "simulate_scene", "write_scene", "default_camera", "camera_names_for",
           "target_points", "visible_mask", "monotonic_mask"]
