"""Planning the configurations of a pan-tilt calibration, and the simulated Biclops-like head.

Planning (seed 004, "random pan, tilt and TCF positions and orientations ... reduced to 60 where the
laser point is in the field of view of both cameras"): robot readings drawn uniformly about the
design's nominal one (``[robot]``: ``range_mm``, ``range_deg``), pan and tilt uniformly within each
camera's limits; a draw is kept when every camera sees the point inside its image (a 5 % margin) in
front of it; from the kept draws the final set is chosen by farthest-point sampling over the
normalised pan, tilt and robot coordinates, so that every axis is exercised from end to end.  The
figure of merit printed with a plan is the condition number of the expected Jacobian (column
scaled) of the identifiable parameters (:func:`rigcal.pantilt.calibrate.condition_number`).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigcal.errors import DegenerateDataError, InputError
from rigcal.io.pantilt import CameraDesign, Design, PanTiltObservations
from rigcal.pantilt.calibrate import (
    GAUGE,
    build_problem,
    condition_number,
    identifiable_set,
    robot_internal,
    to_internal,
)
from rigcal.pantilt.model import PARAMS, project

Array = NDArray[np.float64]

ROBOT_KEYS = ("x", "y", "z", "yaw", "pitch", "roll")
DEFAULT_RANGE_MM = 200.0
DEFAULT_RANGE_DEG = 10.0
MARGIN = 0.05
BATCH = 20_000
MAX_DRAWS = 2_000_000


@dataclass
class Plan:
    observations: PanTiltObservations         # uv: the pixels the design expects
    condition: float
    draws: int
    kept: int


def _visible(design: Design, params: dict[str, dict[str, float]], robot_deg: Array, pan: dict[str, Array],
             tilt: dict[str, Array], X: Array) -> tuple[Array, dict[str, Array]]:
    """Which draws every camera sees ``X`` in (N,), and the pixels per camera."""
    robot = robot_internal(robot_deg)
    ok = np.ones(len(robot_deg), bool)
    pix = {}
    for name, cam in design.cameras.items():
        uv, _, _ = project(to_internal(params[name]), robot, np.radians(pan[name]), np.radians(tilt[name]),
                           np.broadcast_to(X, (len(robot), 3)), jacobians=False)
        mu, mv = MARGIN * cam.width, MARGIN * cam.height
        with np.errstate(invalid="ignore"):
            ok &= (uv[:, 0] > mu) & (uv[:, 0] < cam.width - mu) & (uv[:, 1] > mv) & (uv[:, 1] < cam.height - mv)
        pix[name] = uv
    return ok, pix


def _nominal_robot(design: Design) -> tuple[Array, Array]:
    if not all(k in design.robot for k in ROBOT_KEYS):
        raise InputError("the design has no complete [robot] table (x, y, z in mm, yaw, pitch, roll in degrees): "
                         "planning draws the robot readings about it")
    nominal = np.array([design.robot[k] for k in ROBOT_KEYS])
    ranges = np.array([design.robot.get("range_mm", DEFAULT_RANGE_MM)] * 3 +
                      [design.robot.get("range_deg", DEFAULT_RANGE_DEG)] * 3)
    return nominal, ranges


def plan_configurations(design: Design, point: Array | None = None, n: int = 60, seed: int = 0,
                        params: dict[str, dict[str, float]] | None = None) -> Plan:
    """``n`` configurations in which every camera sees ``point`` (default: the design's), well spread
    (module docstring).  ``params``: the cameras' parameters to plan with (default: the design's)."""
    if n < 1:
        raise InputError(f"the number of configurations must be at least 1, got {n}")
    X = np.asarray(design.point if point is None else point, dtype=float)
    params = params or {c: cam.params for c, cam in design.cameras.items()}
    nominal, ranges = _nominal_robot(design)
    rng = np.random.default_rng(seed)
    kept_robot, kept_pan, kept_tilt = [], {c: [] for c in design.cameras}, {c: [] for c in design.cameras}
    draws = 0
    want = max(20 * n, 200)
    while sum(len(r) for r in kept_robot) < want and draws < MAX_DRAWS:
        robot = nominal + rng.uniform(-1, 1, (BATCH, 6)) * ranges
        pan = {c: rng.uniform(*cam.pan_limits, BATCH) for c, cam in design.cameras.items()}
        tilt = {c: rng.uniform(*cam.tilt_limits, BATCH) for c, cam in design.cameras.items()}
        ok, _ = _visible(design, params, robot, pan, tilt, X)
        draws += BATCH
        kept_robot.append(robot[ok])
        for c in design.cameras:
            kept_pan[c].append(pan[c][ok])
            kept_tilt[c].append(tilt[c][ok])
    robot = np.concatenate(kept_robot)
    if len(robot) < n:
        raise DegenerateDataError(f"only {len(robot)} of {draws} random configurations let every camera see the "
                                  f"point: move the nominal robot reading towards it or widen the joint limits")
    pan = {c: np.concatenate(v) for c, v in kept_pan.items()}
    tilt = {c: np.concatenate(v) for c, v in kept_tilt.items()}
    # farthest-point sampling in the normalised coordinates
    feats = [(robot - nominal) / ranges]
    for c, cam in design.cameras.items():
        feats.append(((pan[c] - np.mean(cam.pan_limits)) / np.ptp(cam.pan_limits))[:, None])
        feats.append(((tilt[c] - np.mean(cam.tilt_limits)) / np.ptp(cam.tilt_limits))[:, None])
    F = np.hstack(feats)
    chosen = [int(rng.integers(len(F)))]
    d = np.linalg.norm(F - F[chosen[0]], axis=1)
    while len(chosen) < n:
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(F - F[k], axis=1))
    chosen = np.array(sorted(chosen))
    robot = robot[chosen]
    _, pix = _visible(design, params, robot, {c: v[chosen] for c, v in pan.items()},
                      {c: v[chosen] for c, v in tilt.items()}, X)
    names = list(design.cameras)
    config = [str(k) for k in range(n) for _ in names]
    obs = PanTiltObservations(
        config=config, camera=[c for _ in range(n) for c in names],
        robot=np.repeat(robot, len(names), axis=0),
        pan=np.array([pan[c][chosen][k] for k in range(n) for c in names]),
        tilt=np.array([tilt[c][chosen][k] for k in range(n) for c in names]),
        uv=np.array([pix[c][k] for k in range(n) for c in names]), point=[""] * len(config), source="plan")
    return Plan(obs, expected_condition(design, obs), draws, len(F))


def expected_condition(design: Design, obs: PanTiltObservations) -> float:
    """Condition number of the column-scaled Jacobian at the design, over the identifiable parameters."""
    problem = build_problem(design, obs)
    _, J = problem.residuals_and_jacobian(problem.x0)
    held = {f"{c}.{g}" for c in problem.camera_names for g in GAUGE}
    free, _ = identifiable_set(J, problem.names, held)
    return condition_number(J[:, free])


# ------------------------------------------------------------------------------------------------
# the simulated head: a Biclops-like pair with the magnitudes of seed 004's Table I
# ------------------------------------------------------------------------------------------------

def biclops_design() -> Design:
    """Two PTU cameras "as designed" (round numbers of the seed's Table I), 640x480, and a point 3 m away."""
    left = dict(tx=111.0, ty=-60.0, tz=222.0, theta_x=0.0, theta_y=0.0, theta_z=45.0, theta_1=90.0, alpha_1=90.0,
                a_1=-9.0, d_1=10.0, theta_2=-90.0, alpha_2=90.0, a_2=54.0, d_2=43.0, f=12.0, u0=320.0, v0=240.0,
                px=100.0, py=100.0)
    right = dict(left, tx=-80.0, ty=122.0, tz=231.0, a_1=-9.5, a_2=45.0, d_2=28.0)
    cams = {name: CameraDesign(name, p, 640, 480, (-60.0, 60.0), (-30.0, 30.0)) for name, p in
            (("left", left), ("right", right))}
    design = Design(cams, np.array([500.0, -3200.0, 1370.0]), {})
    # 1.2 m from the point, the robot moving +-300 mm and +-10 degrees: the point to about 1 mm (docs/pantilt.md)
    design.robot = dict(zip(ROBOT_KEYS, _aim_robot(design))) | {"range_mm": 300.0, "range_deg": 10.0}
    return design


def _aim_robot(design: Design, standoff: float = 1200.0) -> list[float]:
    """A robot reading ``standoff`` mm from the point from which both cameras see it near their image
    centre at pan = tilt = 0 (a grid search over yaw, pitch, roll)."""
    X = design.point
    pos = X + np.array([0.0, standoff, 0.0])
    grid = np.radians(np.arange(-180.0, 180.0, 10.0))
    yaw, pitch, roll = np.meshgrid(grid, np.radians(np.arange(-80.0, 81.0, 10.0)), grid, indexing="ij")
    robot = np.column_stack([np.tile(pos, (yaw.size, 1)), np.degrees(yaw.ravel()), np.degrees(pitch.ravel()),
                             np.degrees(roll.ravel())])
    zero = np.zeros(len(robot))
    score = np.zeros(len(robot))
    for name, cam in design.cameras.items():
        uv, _, _ = project(to_internal(cam.params), robot_internal(robot), zero, zero, np.tile(X, (len(robot), 1)),
                           jacobians=False)
        score += np.hypot(uv[:, 0] - cam.width / 2, uv[:, 1] - cam.height / 2)
    score = np.where(np.isfinite(score), score, np.inf)
    best = robot[int(np.argmin(score))]
    return [float(v) for v in best]


def perturbed_truth(design: Design, seed: int) -> dict[str, dict[str, float]]:
    """True parameters about the design (file units): translations +-2 mm, angles +-0.5 degree (1 sigma),
    principal point +-5 px, px, py +-1 %; f as designed (the gauge: the data cannot tell it)."""
    rng = np.random.default_rng(seed)
    truth = {}
    for name, cam in design.cameras.items():
        p = dict(cam.params)
        for k in PARAMS:
            if k in ("tx", "ty", "tz", "a_1", "d_1", "a_2", "d_2"):
                p[k] += rng.normal(0, 2.0)
            elif k.startswith(("theta", "alpha")):
                p[k] += rng.normal(0, 0.5)
            elif k in ("u0", "v0"):
                p[k] += rng.normal(0, 5.0)
            elif k in ("px", "py"):
                p[k] *= 1 + rng.normal(0, 0.01)
        truth[name] = p
    return truth


def simulate_observations(design: Design, truth: dict[str, dict[str, float]], point: Array, n: int = 60,
                          noise_px: float = 0.5, seed: int = 0) -> PanTiltObservations:
    """A plan made with the design, observed through the ``truth`` with Gaussian pixel noise."""
    plan = plan_configurations(design, point, n, seed, params=truth)
    obs = copy.deepcopy(plan.observations)
    rng = np.random.default_rng(seed + 1_000_003)
    obs.uv = obs.uv + rng.normal(0, noise_px, obs.uv.shape)
    obs.source = "simulated"
    return obs
