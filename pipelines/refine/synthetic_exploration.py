"""A synthetic exploration for :mod:`edgeparts.pipelines.refine`: the measurement model of
the graph's docstring (:mod:`edgeparts.pipelines.refine.graph`), simulated honestly (tests
and ``benchmarks/refine.py``)."""

from __future__ import annotations

import math

import numpy as np

from edgeparts.errors import InputError
from edgeparts.geometry import (
    check_count,
    check_rng,
    invert_transforms,
    random_directions,
    se3_exp,
)
from edgeparts.pipelines.refine.graph import GraspObservations, _check_sigma

__all__ = ["simulate_observations"]


def _perturb(T: np.ndarray, sigma: tuple[float, float], rng: np.random.Generator) -> np.ndarray:
    """``T exp(xi)`` with xi Gaussian, per-axis sigmas (rad, m)."""
    xi = rng.normal(size=(T.shape[0], 6)) * np.repeat(np.asarray(sigma, dtype=np.float64), 3)
    return T @ se3_exp(xi)


def _gross(n: int, rng: np.random.Generator) -> np.ndarray:
    """Gross errors: 3-10 cm and 10-45 degrees about random directions."""
    xi = np.zeros((n, 6))
    xi[:, :3] = random_directions(n, rng) * rng.uniform(math.radians(10), math.radians(45), (n, 1))
    xi[:, 3:] = random_directions(n, rng) * rng.uniform(0.03, 0.10, (n, 1))
    return se3_exp(xi)


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """cam2base (n, 4, 4) of optical frames (z forward, y down) at eye looking at target."""
    z = target - eye
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    T = np.zeros((eye.shape[0], 4, 4))
    T[:, :3, :3] = np.stack([x, np.cross(z, x), z], axis=-1)
    T[:, :3, 3] = eye
    T[:, 3, 3] = 1.0
    return T


def simulate_observations(
    n: int,
    rng: np.random.Generator,
    *,
    outlier_fraction: float = 0.2,
    extrinsic: tuple[float, float] = (math.radians(1.0), 0.01),
    with_markers: bool = True,
    trials_per_placement: int = 4,
    kinematic_noise: tuple[float, float] = (math.radians(0.2), 0.001),
    vision_noise: tuple[float, float] = (math.radians(1.5), 0.003),
    marker_noise: tuple[float, float] = (math.radians(1.0), 0.002),
    marker_outlier_fraction: float | None = None,
    missing_fraction: float = 0.0,
) -> tuple[GraspObservations, dict[str, np.ndarray]]:
    """Simulate a grasp exploration under the measurement model of the module docstring.

    Objects stand upright at random positions and yaws on a table in front of the robot
    (x 0.45-0.75 m, y +-0.25 m); each placement lasts ``trials_per_placement`` trials. A
    head camera about 0.85 m from the object looks at it at view time and at the gripper at
    close time, from a slightly different pose each time (2 cm, 3 cm aim jitter). Grasps
    approach the object centre from 6-12 cm above the table with a random roll.

    Parameters
    ----------
    n : int
        Trials.
    rng : numpy.random.Generator
    outlier_fraction : float
        Probability that a vision estimate is a gross outlier (3-10 cm, 10-45 deg).
    extrinsic : (float, float), (rad, m)
        Magnitudes of the camera mounting error E (random axis and direction).
    with_markers : bool
        Simulate the gripper tracker (``gripper2cam``, ``cam2base_close``).
    trials_per_placement : int
    kinematic_noise, vision_noise, marker_noise : (float, float), (rad, m)
        Per-axis standard deviations of right-perturbation noise; zeros allowed.
    marker_outlier_fraction : float or None
        Probability of a gross tracker outlier; None: half of ``outlier_fraction``.
    missing_fraction : float
        Probability that a vision estimate is missing (NaN).

    Returns
    -------
    observations : GraspObservations
    truth : dict of ndarray
        "gripper2object", "object2base", "gripper2base" (n, 4, 4); "extrinsic" (4, 4);
        "cam2base_view", "cam2base_close" (true camera poses, (n, 4, 4)); "vision_outlier",
        "marker_outlier", "vision_missing" (n,) bool; "placement" (n,) int.
    """
    n = check_count(n)
    rng = check_rng(rng)
    k = check_count(trials_per_placement, "trials_per_placement")
    kin, vis = (
        _check_sigma("kinematic_noise", kinematic_noise, allow_zero=True),
        _check_sigma("vision_noise", vision_noise, allow_zero=True),
    )
    mar = _check_sigma("marker_noise", marker_noise, allow_zero=True)
    ext = _check_sigma("extrinsic", extrinsic, allow_zero=True)
    fo = marker_outlier_fraction
    fractions = {"outlier_fraction": outlier_fraction, "missing_fraction": missing_fraction}
    fractions["marker_outlier_fraction"] = outlier_fraction / 2 if fo is None else fo
    for name, value in fractions.items():
        if not 0.0 <= float(value) <= 1.0:
            msg = f"Expected {name} in [0, 1], got {value!r}."
            raise InputError(msg)

    placement = np.arange(n) // k
    m = int(placement[-1]) + 1
    yaw = rng.uniform(-np.pi, np.pi, m)
    obj = np.zeros((m, 4, 4))
    obj[:, 0, 0], obj[:, 0, 1], obj[:, 1, 0], obj[:, 1, 1] = (
        np.cos(yaw),
        -np.sin(yaw),
        np.sin(yaw),
        np.cos(yaw),
    )
    obj[:, 2, 2] = obj[:, 3, 3] = 1.0
    obj[:, :3, 3] = np.stack(
        [rng.uniform(0.45, 0.75, m), rng.uniform(-0.25, 0.25, m), np.full(m, 0.06)], axis=-1
    )
    object2base = obj[placement]

    # Grasps: approach directions from above the table, 6-12 cm from the object centre.
    d = random_directions(n, rng)
    d[:, 2] = np.abs(d[:, 2]) * 0.8 + 0.2
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    z = -d
    x = np.cross(z, random_directions(n, rng))
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    g2o = np.zeros((n, 4, 4))
    g2o[:, :3, :3] = np.stack([x, np.cross(z, x), z], axis=-1)
    g2o[:, :3, 3] = d * rng.uniform(0.06, 0.12, (n, 1))
    g2o[:, 3, 3] = 1.0
    gripper2base = object2base @ g2o

    xi_e = np.concatenate(
        [random_directions(1, rng)[0] * ext[0], random_directions(1, rng)[0] * ext[1]]
    )
    E = se3_exp(xi_e)
    head = np.array([0.05, 0.0, 0.75])
    cam_view = _look_at(
        head + rng.normal(0, 0.02, (n, 3)), object2base[:, :3, 3] + rng.normal(0, 0.03, (n, 3))
    )
    cam_close = _look_at(
        head + rng.normal(0, 0.02, (n, 3)), gripper2base[:, :3, 3] + rng.normal(0, 0.03, (n, 3))
    )
    E_inv = invert_transforms(E)

    object2cam = _perturb(invert_transforms(cam_view) @ object2base, vis, rng)
    v_out = rng.random(n) < fractions["outlier_fraction"]
    object2cam[v_out] = object2cam[v_out] @ _gross(int(v_out.sum()), rng)
    missing = rng.random(n) < fractions["missing_fraction"]
    object2cam[missing] = np.nan
    gripper2cam = cam2base_close = None
    m_out = np.zeros(n, dtype=bool)
    if with_markers:
        gripper2cam = _perturb(invert_transforms(cam_close) @ gripper2base, mar, rng)
        m_out = rng.random(n) < fractions["marker_outlier_fraction"]
        gripper2cam[m_out] = gripper2cam[m_out] @ _gross(int(m_out.sum()), rng)
        cam2base_close = cam_close @ E_inv
    obs = GraspObservations(
        gripper2base=_perturb(gripper2base, kin, rng),
        object2cam=object2cam,
        cam2base_view=cam_view @ E_inv,
        gripper2cam=gripper2cam,
        cam2base_close=cam2base_close,
        placement=placement,
    )
    truth = {
        "gripper2object": g2o,
        "object2base": object2base,
        "gripper2base": gripper2base,
        "extrinsic": E,
        "cam2base_view": cam_view,
        "cam2base_close": cam_close,
        "vision_outlier": v_out & ~missing,
        "marker_outlier": m_out,
        "vision_missing": missing,
        "placement": placement,
    }
    return obs, truth
