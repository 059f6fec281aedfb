"""The simulation loop of :func:`edgeparts.sim.recorder.record_exploration`: render, track,
grasp and publish, in the recording's timeline (see that module's docstring)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from edgeparts.bags import RecordingConfig, RecordingWriter, Trial
from edgeparts.camera import CameraInfo
from edgeparts.geometry import invert_transforms
from edgeparts.progress import progress_bar
from edgeparts.sim.objects import OBJECTS
from edgeparts.sim.recorder.robot import (
    JOINT_NAMES,
    GraspWorld,
    camera_pose,
    perturbation,
    random_rotvec,
    rest_pose,
    small_transform,
    table_pose,
)
from edgeparts.sim.recorder.settings import ExplorationSettings
from edgeparts.sim.recorder.truth import GroundTruth
from edgeparts.sim.render import SceneRenderer, StereoRender
from edgeparts.sim.scenes import object_scene

__all__: list[str] = []

_NS = 1_000_000_000
LEFT, RIGHT, HEAD = "stereo_left_optical", "stereo_right_optical", "head"
# The true mount of the left camera on the head: optical z = head x, x = -head y, y = -head z.
_MOUNT = np.array(
    [[0.0, 0.0, 1.0, 0.06], [-1.0, 0.0, 0.0, 0.045], [0.0, -1.0, 0.0, 0.08], [0, 0, 0, 1.0]]
)
_TABLE_X, _TABLE_Y = (0.45, 0.60), (-0.12, 0.12)


def _ns(seconds: float) -> int:
    return round(seconds * _NS)


def cameras(rig: StereoRender) -> tuple[CameraInfo, CameraInfo]:
    """The ideal rectified camera_info of both cameras (right: P[0, 3] = -fx baseline)."""
    K = rig.K
    P_left = np.hstack([K, np.zeros((3, 1))])
    P_right = P_left.copy()
    P_right[0, 3] = -K[0, 0] * rig.baseline
    left = CameraInfo(rig.width, rig.height, K, P=P_left, name="stereo_left")
    right = CameraInfo(rig.width, rig.height, K, P=P_right, name="stereo_right")
    return left, right


def _stack(items: list[np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
    return np.array(items, dtype=np.float64).reshape(-1, *shape) if items else np.zeros((0, *shape))


def simulate(
    w: RecordingWriter,
    name: str,
    s: ExplorationSettings,
    scene_rng: np.random.Generator,
    place_rng: np.random.Generator,
    noise_rng: np.random.Generator,
    grasp_rng: np.random.Generator,
    progress: str | None,
) -> GroundTruth:
    cfg: RecordingConfig = w.config
    mesh = OBJECTS[name]()
    rest = rest_pose(name, mesh, s.stand_height)
    scene = object_scene(name, scene_rng, segments=s.segments)
    edge_points, edge_tangents = scene.edge_samples(2e-3)
    light_base = np.asarray(scene.light_direction)
    centre_obj = 0.5 * (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0))
    radius = float(np.linalg.norm(mesh.vertices - centre_obj, axis=1).max())
    distance = s.distance or (4.2 * radius, 5.6 * radius)
    left_info, right_info = cameras(s.rig)

    E = small_transform(
        s.extrinsic_translation * _unit(noise_rng), random_rotvec(noise_rng, s.extrinsic_rotation)
    )
    mount_true = _MOUNT
    mount_pub = mount_true @ invert_transforms(E)
    t0 = s.start_ns
    w.write_transforms(
        t0,
        [(HEAD, LEFT, mount_pub), (LEFT, RIGHT, invert_transforms(s.rig.left2right))],
        static=True,
    )

    views: dict[str, list[Any]] = {k: [] for k in ("stamp", "trial", "cam", "head")}
    tracks: dict[str, list[Any]] = {
        k: [] for k in ("stamp", "view", "true", "meas", "dp", "dr", "out")
    }
    bar = progress_bar(s.n_survey + s.n_trials, progress, "view")

    def head_at(stamps: list[int], head2base: np.ndarray) -> None:
        w.write_tf(
            np.array(stamps, dtype=np.int64),
            cfg.base_frame,
            HEAD,
            np.repeat(head2base[None], len(stamps), 0),
        )

    def view(
        renderer: SceneRenderer,
        stamp: int,
        object2base: np.ndarray,
        trial: int,
        azimuth: float,
        track: bool,
    ) -> np.ndarray:
        centre = object2base[:3, :3] @ centre_obj + object2base[:3, 3]
        cam2base = camera_pose(centre, place_rng, distance, s.elevation, azimuth, s.aim_jitter)
        head2base = cam2base @ invert_transforms(mount_true)
        head_at([stamp - _ns(s.settle), stamp], head2base)
        frame = renderer.render_stereo(s.rig, invert_transforms(object2base) @ cam2base)
        for side, info, image, frame_id in (
            ("left", left_info, frame.left, LEFT),
            ("right", right_info, frame.right, RIGHT),
        ):
            w.write_camera_info(stamp, side, info, frame_id)
            w.write_image(stamp, side, image, frame_id)
        views["stamp"].append(stamp)
        views["trial"].append(trial)
        views["cam"].append(cam2base)
        views["head"].append(head2base)
        if track:
            true = invert_transforms(cam2base) @ object2base
            n = s.tracker_samples
            pert = perturbation(
                noise_rng,
                n,
                s.tracker_position_sigma,
                s.tracker_rotation_sigma,
                s.outlier_fraction,
                s.outlier_position,
                s.outlier_rotation,
            )
            meas = pert.apply(np.repeat(true[None], n, 0))
            # At frame rate during the settle time, the last one with the images.
            stamps = stamp - (np.arange(n)[::-1] * _ns(s.settle)) // max(n, 1)
            w.write_tf(stamps.astype(np.int64), LEFT, cfg.object_frame, meas)
            for j in range(n):
                for key, val in (
                    ("stamp", int(stamps[j])),
                    ("view", len(views["stamp"]) - 1),
                    ("true", true),
                    ("meas", meas[j]),
                    ("dp", pert.position[j]),
                    ("dr", pert.rotvec[j]),
                    ("out", bool(pert.outlier[j])),
                ):
                    tracks[key].append(val)
        bar.update()
        return head2base

    # One renderer for the whole recording: the light is fixed in the base frame, so it moves
    # in the object's frame with each placement; only the light changes between trials.
    renderer = SceneRenderer(scene)

    def light_for(object2base: np.ndarray) -> SceneRenderer:
        renderer.set_light(object2base[:3, :3].T @ light_base)
        return renderer

    world = GraspWorld(
        name,
        mesh,
        s.sim,
        grasp_rng,
        height=s.stand_height,
        rest=rest,
        roll_jitter=s.roll_jitter,
        oracle=s.oracle.value,
    )  # type: ignore[union-attr]
    trials: dict[str, list[Any]] = {
        k: []
        for k in (
            "obj",
            "start",
            "close",
            "outcome",
            "success",
            "held",
            "table",
            "eps",
            "status",
            "redraws",
            "g2b",
            "g2o",
            "req",
            "gstamps",
            "gtrue",
            "gdp",
            "gdr",
            "mstamp",
            "mtrue",
            "mmeas",
            "mdp",
            "mdr",
            "mout",
        )
    }
    try:
        survey = table_pose(rest, place_rng, _TABLE_X, _TABLE_Y)
        az0 = place_rng.uniform(-math.pi, math.pi)
        light_for(survey)
        for i in range(s.n_survey):
            az = az0 + 2 * math.pi * i / s.n_survey + place_rng.uniform(-0.2, 0.2)
            view(renderer, t0 + _ns(1.0 + i), survey, -1, az, True)
        start = t0 + _ns(1.0 + s.n_survey)
        for k in range(s.n_trials):
            object2base = table_pose(rest, place_rng, _TABLE_X, _TABLE_Y)
            close = start + _ns(1.0 + s.approach)
            track = bool(place_rng.random() >= s.tracker_dropout)
            head2base = view(
                light_for(object2base),
                start + _ns(0.5),
                object2base,
                k,
                place_rng.uniform(-math.pi, math.pi),
                track,
            )
            head_at([close, close + _ns(1.0)], head2base)
            a = world.attempt(object2base, grasp_rng, s.max_draws)
            _publish_grasp(
                w,
                cfg,
                s,
                k,
                name,
                object2base,
                a,
                start,
                close,
                head2base @ mount_true,
                noise_rng,
                trials,
            )
            start = close + _ns(2.0)
    finally:
        world.close()
        renderer.close()
        bar.close()

    return GroundTruth(
        header={},
        extrinsic_error=E,
        mount_true=mount_true,
        mount_published=mount_pub,
        survey_object2base=survey,
        view_stamps_ns=np.array(views["stamp"], dtype=np.int64),
        view_trial=np.array(views["trial"], dtype=np.int64),
        view_cam2base=_stack(views["cam"], (4, 4)),
        view_head2base=_stack(views["head"], (4, 4)),
        tracker_stamps_ns=np.array(tracks["stamp"], dtype=np.int64),
        tracker_view=np.array(tracks["view"], dtype=np.int64),
        tracker_object2cam_true=_stack(tracks["true"], (4, 4)),
        tracker_object2cam=_stack(tracks["meas"], (4, 4)),
        tracker_noise_position=_stack(tracks["dp"], (3,)),
        tracker_noise_rotvec=_stack(tracks["dr"], (3,)),
        tracker_outlier=np.array(tracks["out"], dtype=bool),
        trial_ids=np.arange(s.n_trials, dtype=np.int64),
        trial_object2base=_stack(trials["obj"], (4, 4)),
        trial_start_ns=np.array(trials["start"], dtype=np.int64),
        trial_close_ns=np.array(trials["close"], dtype=np.int64),
        trial_outcome_ns=np.array(trials["outcome"], dtype=np.int64),
        trial_success=np.array(trials["success"], dtype=bool),
        trial_held=np.array(trials["held"], dtype=bool),
        trial_table_contact=np.array(trials["table"], dtype=bool),
        trial_quality=np.array(trials["eps"], dtype=np.float64),
        trial_status=np.array(trials["status"], dtype="U24"),
        trial_redraws=np.array(trials["redraws"], dtype=np.int64),
        gripper2base=_stack(trials["g2b"], (4, 4)),
        gripper2object=_stack(trials["g2o"], (4, 4)),
        requested2object=_stack(trials["req"], (4, 4)),
        gripper_stamps_ns=np.array(trials["gstamps"], dtype=np.int64).reshape(-1, s.n_approach),
        gripper_samples_true=_stack(trials["gtrue"], (s.n_approach, 4, 4)),
        gripper_noise_position=_stack(trials["gdp"], (s.n_approach, 3)),
        gripper_noise_rotvec=_stack(trials["gdr"], (s.n_approach, 3)),
        marker_stamps_ns=np.array(trials["mstamp"], dtype=np.int64),
        marker_gripper2cam_true=_stack(trials["mtrue"], (4, 4)),
        marker_gripper2cam=_stack(trials["mmeas"], (4, 4)),
        marker_noise_position=_stack(trials["mdp"], (3,)),
        marker_noise_rotvec=_stack(trials["mdr"], (3,)),
        marker_outlier=np.array(trials["mout"], dtype=bool),
        edge_points=edge_points,
        edge_tangents=edge_tangents,
    )


def _unit(rng: np.random.Generator) -> np.ndarray:
    u = rng.normal(size=3)
    return u / np.linalg.norm(u)


def _publish_grasp(
    w: RecordingWriter,
    cfg: RecordingConfig,
    s: ExplorationSettings,
    k: int,
    name: str,
    object2base: np.ndarray,
    a: Any,
    start: int,
    close: int,
    cam2base: np.ndarray,
    noise_rng: np.random.Generator,
    out: dict[str, list[Any]],
) -> None:
    """The approach (gripper tf + joint states), the marker at closing and the outcome."""
    m = s.n_approach
    stamps = np.linspace(close - _ns(s.approach), close, m).round().astype(np.int64)
    frac = np.linspace(0.0, 1.0, m)
    reach = np.minimum(frac / 0.7, 1.0)  # the hand reaches the pose at 70 % of the approach
    squeeze = np.clip((frac - 0.7) / 0.3, 0.0, 1.0)  # then the fingers close
    travel = a.reached[:3, 3] - (a.requested[:3, 3] - s.sim.backoff * a.requested[:3, 2])
    poses = np.repeat(a.reached[None], m, axis=0)
    poses[:, :3, 3] = a.reached[:3, 3] - (1.0 - reach)[:, None] * travel
    true = object2base @ poses
    pert = perturbation(
        noise_rng,
        m,
        s.kinematic_position_sigma,
        s.kinematic_rotation_sigma,
        0.0,
        (0.0, 0.0),
        (0.0, 0.0),
    )
    w.write_tf(stamps, cfg.base_frame, cfg.gripper_frame, pert.apply(true))
    open_joints = np.concatenate([a.joints[:2], np.zeros(6)])
    for t, q in zip(stamps, squeeze, strict=True):
        w.write_joint_states(int(t), JOINT_NAMES, open_joints + q * (a.joints - open_joints))
    g2b = true[-1]
    marker_true = invert_transforms(cam2base) @ g2b
    mp = perturbation(
        noise_rng,
        1,
        s.marker_position_sigma,
        s.marker_rotation_sigma,
        s.marker_outlier_fraction,
        s.outlier_position,
        s.outlier_rotation,
    )
    marker = mp.apply(marker_true[None])[0]
    w.write_tf(close, LEFT, cfg.gripper_marker_frame, marker)
    outcome = close + _ns(1.0)
    w.write_outcome(Trial(k, name, a.success, a.epsilon, cfg.gripper_frame, start, close, outcome))
    for key, val in (
        ("obj", object2base), ("start", start), ("close", close), ("outcome", outcome),
        ("success", a.success), ("held", a.held), ("table", a.table_contact), ("eps", a.epsilon),
        ("status", a.status.value), ("redraws", a.redraws), ("g2b", g2b), ("g2o", a.reached),
        ("req", a.requested), ("gstamps", stamps), ("gtrue", true), ("gdp", pert.position),
        ("gdr", pert.rotvec), ("mstamp", close), ("mtrue", marker_true), ("mmeas", marker),
        ("mdp", mp.position[0]), ("mdr", mp.rotvec[0]), ("mout", bool(mp.outlier[0])),
    ):  # fmt: skip
        out[key].append(val)
