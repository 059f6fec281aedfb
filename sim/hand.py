"""A kinematic three-finger Barrett hand for PyBullet, generated as a URDF.

The hand reproduces GraspIt's BarrettHand model (``models/robots/Barrett/Barrett.xml``,
BH-262), the hand of the paper's simulated experiment (Sec. V-A): its kinematics, and
collision shapes (boxes and cylinders, :attr:`HandSpec.link_shapes`) measured from its
meshes (``palm.iv``, ``link1-3.iv``; docs/simulation_hand.md lists every figure). It has
no dynamics: it is posed with ``resetBasePositionAndOrientation`` / ``resetJointState`` and
asks PyBullet only for distances (``getClosestPoints``).

Palm frame (the project's gripper frame)
----------------------------------------
The origin is the centre of the palm's contact face; +z is the approach direction, out of
the palm towards the object; the palm plate (88.6 x 53 x 9.8 mm) lies in z < 0, the knuckle
housings stand 12.8 mm proud of it. The fingers close towards the +z axis. Finger F3 is
fixed, its flex axis at (0, -50, -1) mm; the spreading fingers F1 and F2 turn about
palm-normal axes at (+25, 0) and (-25, 0) mm, their flex axes 50 mm from those axes, at
(+25, 50) and (-25, 50) mm when the spread is 0 (F1, F2 side by side, opposite F3). A spread
``s`` turns F1 by ``s`` about -z and F2 by ``s`` about +z (both outwards), so at
``s = pi/2`` they face each other along x.

Fingers
-------
Each finger is a proximal link (70 mm flex axis to distal axis) and a distal link (55 mm).
Proximal joint ``q_p`` in [0, 144 deg] after a fixed 5 deg offset (GraspIt's): 0 is
nearly flat, closing turns the tip towards +z. The distal link is bent towards +z by a
fixed 40 deg offset (GraspIt: distal angle = proximal / 3 + 40 deg) plus the distal joint
``q_d`` in [0, 48 deg]; the coupled close drives ``q_d = q_p / 3`` until the proximal link
is stopped (breakaway), see :mod:`edgeparts.sim.grasping`. All angles in radians, lengths
in metres.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import pybullet as p

from edgeparts.errors import InputError
from edgeparts.geometry import (
    check_transform,
    matrix_from_quaternion,
    quaternion_from_matrix,
    wxyz_from_xyzw,
    xyzw_from_wxyz,
)
from edgeparts.io.files import write_text_atomic

__all__ = ["FINGERS", "Hand", "HandSpec", "check_pose", "urdf_text", "write_urdf"]

FINGERS = ("f1", "f2", "f3")
_POSE_ATOL = 1e-6
_LINK_MASS = 0.1  # kg; irrelevant (no dynamics) but URDF links need an inertial block


def check_pose(name: str, pose: object) -> np.ndarray:
    """Return ``pose`` as a float64 (4, 4) rigid transform, or raise :class:`InputError`.

    :func:`edgeparts.geometry.check_transform` with the name first (the simulator's order).

    Parameters
    ----------
    name : str
        Name of the input, used in error messages.
    pose : array_like of shape (4, 4), metres
        Bottom row (0, 0, 0, 1) and an orthonormal rotation block with determinant +1
        (within 1e-6).

    Returns
    -------
    ndarray of shape (4, 4), float64
    """
    return check_transform(pose, name, atol=_POSE_ATOL)


@dataclass(frozen=True)
class HandSpec:
    """Dimensions (metres) and joint limits (radians) of the Barrett hand, after GraspIt.

    The defaults are GraspIt's BarrettHand (``models/robots/Barrett``): the kinematics of
    ``Barrett.xml`` and the collision shapes measured from its meshes (``palm.iv``,
    ``link1.iv``-``link3.iv``), as boxes and cylinders; docs/simulation_hand.md lists them.
    Every link frame has x along the link (radially outwards when open), y along the joint
    axis and +z on the grasping side.

    Attributes
    ----------
    palm_width, palm_length, palm_thickness : float, metres
        The palm's contact plate along x, y and z (GraspIt: a disc of radius 44.5 mm cut to
        |y| <= 26.5 mm, 9.8 mm thick); its face is the plane z = 0.
    palm_depth : float, metres
        Depth of the palm body below the face (82.9 mm); its lower part is a block
        ``palm_width`` square from ``palm_depth`` up to ``slot_top``.
    slot_top : float, metres
        Depth of the slot between plate and body that the knuckles sit in (34.5 mm).
    spread_offset : float, metres
        |x| of the spread axes of F1 and F2 (25 mm).
    knuckle_radius : float, metres
        Distance from a spread axis to the flex axis of F1/F2, and |y| of F3's (50 mm).
    axis_height : float, metres
        Height of the flex axes above the palm face (GraspIt: -1 mm, just below it).
    knuckle_width : float, metres
        Width of the knuckle housings (F3's on the palm, link1 of F1 and F2), 24.8 mm.
    knuckle_inner : float, metres
        Radial distance from the palm centre (F3) or spread axis (F1, F2) where the housing
        begins (27.6 mm).
    knuckle_top : float, metres
        Height of the housings above the palm face (12.8 mm): round heads about the flex
        axes that stand proud of the face.
    proximal_length, distal_length : float, metres
        Joint axis to joint axis, and joint axis to fingertip frame (70, 55 mm).
    proximal_span : (float, float), metres
        Where the proximal link's body runs along it, from its axis (14.25-57.75 mm).
    proximal_width : float, metres
        Its width along the joint axis (18.9 mm).
    proximal_faces : (float, float), metres
        Its back and inner (grasping) faces, below and above the joint line (-10, +14 mm).
    distal_span : (float, float), metres
        The distal link's body along it from its axis (-10.5 to 57 mm: the clevis around
        the joint, the body, and the 2 mm tip beyond the tip frame).
    distal_width : float, metres
        Its width (23 mm).
    distal_faces : (float, float), metres
        Its back and inner faces (-5.3, +10.7 mm).
    spread_limit : float, radians
        Upper limit of the spread; the range is [0, spread_limit] (pi).
    proximal_offset : float, radians
        Angle of the proximal link above the palm plane at joint 0 (GraspIt: 5 deg).
    proximal_limit : float, radians
        Upper limit of the proximal joints (GraspIt: 144 deg).
    distal_limit : float, radians
        Upper limit of the distal joints beyond the fixed offset (48 deg: 144 / 3).
    distal_offset : float, radians
        Fixed bend of the distal link relative to the proximal link at ``q_d = 0`` (40 deg).
    coupling : float
        Distal rate over proximal rate while both close together (1/3).
    """

    palm_width: float = 0.0886
    palm_length: float = 0.053
    palm_thickness: float = 0.0098
    palm_depth: float = 0.0829
    slot_top: float = 0.0345
    spread_offset: float = 0.025
    knuckle_radius: float = 0.050
    axis_height: float = -0.001
    knuckle_width: float = 0.0248
    knuckle_inner: float = 0.0276
    knuckle_top: float = 0.0128
    proximal_length: float = 0.070
    proximal_span: tuple[float, float] = (0.01425, 0.05775)
    proximal_width: float = 0.0189
    proximal_faces: tuple[float, float] = (-0.010, 0.014)
    distal_length: float = 0.055
    distal_span: tuple[float, float] = (-0.0105, 0.057)
    distal_width: float = 0.023
    distal_faces: tuple[float, float] = (-0.0053, 0.0107)
    spread_limit: float = math.pi
    proximal_offset: float = math.radians(5.0)
    proximal_limit: float = math.radians(144.0)
    distal_limit: float = math.radians(48.0)
    distal_offset: float = math.radians(40.0)
    coupling: float = 1.0 / 3.0

    def __post_init__(self) -> None:
        signed = ("axis_height", "spread_offset", "proximal_offset", "distal_offset")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple):
                ok = len(value) == 2 and all(math.isfinite(v) for v in value)
                ok = ok and value[0] < value[1]
                if not ok:
                    msg = f"Expected HandSpec.{f.name} as (low, high) metres, got {value!r}."
                    raise InputError(msg)
                continue
            ok = math.isfinite(value) and (
                True
                if f.name == "axis_height"
                else value >= 0.0
                if f.name in signed
                else value > 0.0
            )
            if not ok:
                bound = ">= 0" if f.name in signed else "> 0"
                msg = f"Expected HandSpec.{f.name} to be a finite number {bound}, got {value!r}."
                raise InputError(msg)
        if self.spread_limit > math.pi + 1e-12:
            msg = f"Expected HandSpec.spread_limit <= pi, got {self.spread_limit!r}."
            raise InputError(msg)

    def link_shapes(self, link: str) -> list[tuple[str, tuple[float, ...], tuple[float, ...]]]:
        """The collision shapes of a link, in its frame: ``(kind, centre (3,), size)`` with
        kind ``"box"`` (size = the three edge lengths) or ``"cylinder"`` along the link's y
        axis (size = (radius, length)).

        Parameters
        ----------
        link : {"palm", "knuckle", "proximal", "distal"}
            ``"knuckle"`` is the housing of F1 or F2 (link1), in the frame of its spread
            joint with x towards the flex axis.
        """
        s = self
        if link == "palm":
            w, lp, t = s.palm_width, s.palm_length, s.palm_thickness
            body = s.palm_depth - s.slot_top
            spine = (-0.0428, 0.0119)  # GraspIt's spine between plate and body, along y
            housing = self._housing(-1.0)
            return [
                ("box", (0.0, 0.0, -0.5 * t), (w, lp, t)),
                ("box", (0.0, 0.0, -s.slot_top - 0.5 * body), (w, w, body)),
                (
                    "box",
                    (0.0, 0.5 * sum(spine), -0.5 * (s.slot_top + t)),
                    (s.knuckle_width, spine[1] - spine[0], s.slot_top - t),
                ),
                *housing,
            ]
        if link == "knuckle":
            return self._housing(1.0, radial_axis="x")
        if link == "proximal":
            (a, b), (lo, hi) = s.proximal_span, s.proximal_faces
            return [
                ("box", (0.5 * (a + b), 0.0, 0.5 * (lo + hi)), (b - a, s.proximal_width, hi - lo)),
                ("cylinder", (s.proximal_length, 0.0, 0.5 * (lo + hi)), (0.009, 0.0074)),
            ]
        if link == "distal":
            (a, b), (lo, hi) = s.distal_span, s.distal_faces
            return [
                ("box", (0.5 * (a + b), 0.0, 0.5 * (lo + hi)), (b - a, s.distal_width, hi - lo))
            ]
        msg = (
            f"Unknown hand link {link!r}; valid links are 'palm', 'knuckle', 'proximal', 'distal'."
        )
        raise InputError(msg)

    def _housing(
        self, sign: float, radial_axis: str = "y"
    ) -> list[tuple[str, tuple[float, ...], tuple[float, ...]]]:
        """A knuckle housing: a block from ``knuckle_inner`` out to the flex axis, from the
        slot up to ``knuckle_top``, and a round head about the flex axis, in a frame whose
        ``radial_axis`` points (times ``sign``) from the palm centre or spread axis to it."""
        s = self
        r0, r1 = s.knuckle_inner, s.knuckle_radius
        head = s.knuckle_top - s.axis_height
        z0 = -s.slot_top
        block_c, block_len = sign * 0.5 * (r0 + r1), r1 - r0
        if radial_axis == "y":
            return [
                ("box", (0.0, block_c, 0.5 * (z0 + s.knuckle_top)),
                 (s.knuckle_width, block_len, s.knuckle_top - z0)),
                ("xcylinder", (0.0, sign * r1, s.axis_height), (head, s.knuckle_width)),
            ]  # fmt: skip
        return [
            ("box", (block_c, 0.0, 0.5 * (z0 + s.knuckle_top)),
             (block_len, s.knuckle_width, s.knuckle_top - z0)),
            ("cylinder", (sign * r1, 0.0, s.axis_height), (head, s.knuckle_width)),
        ]  # fmt: skip

    def reach(self, link: str) -> float:
        """Largest distance (metres) from a link's joint axis to a point of its shapes.

        Parameters
        ----------
        link : {"proximal", "distal"}

        Returns
        -------
        float, metres
            Bounds how far a link point moves per radian about its own joint axis.
        """
        out = 0.0
        for kind, (cx, _, cz), size in self.link_shapes(link):
            if kind == "box":
                hx, hz = 0.5 * size[0], 0.5 * size[2]
                corners = [(cx + a * hx, cz + b * hz) for a in (-1, 1) for b in (-1, 1)]
                out = max(out, *(math.hypot(x, z) for x, z in corners))
            else:
                out = max(out, math.hypot(cx, cz) + size[0])
        return out


def _f(x: float) -> str:
    return f"{x:.10g}"


def _xyz(*v: float) -> str:
    return " ".join(_f(x) for x in v)


def _link(name: str, shapes: Sequence[tuple[str, tuple[float, ...], tuple[float, ...]]]) -> str:
    inertial = (
        f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{_LINK_MASS}"/>'
        '<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>\n'
    )
    geometry = ""
    for kind, centre, size in shapes:
        if kind == "box":
            rpy, geom = "0 0 0", f'<box size="{_xyz(*size)}"/>'
        else:  # URDF cylinders run along their z: turn them onto y (or x)
            rpy = (
                _xyz(0.5 * math.pi, 0.0, 0.0)
                if kind == "cylinder"
                else _xyz(0.0, 0.5 * math.pi, 0.0)
            )
            geom = f'<cylinder radius="{_f(size[0])}" length="{_f(size[1])}"/>'
        shape = f'<origin xyz="{_xyz(*centre)}" rpy="{rpy}"/><geometry>{geom}</geometry>'
        geometry += f"    <visual>{shape}</visual>\n    <collision>{shape}</collision>\n"
    return f'  <link name="{name}">\n{inertial}{geometry}  </link>\n'


def _joint(
    name: str,
    parent: str,
    child: str,
    xyz: Sequence[float],
    rpy: Sequence[float],
    axis: Sequence[float],
    upper: float,
) -> str:
    return (
        f'  <joint name="{name}" type="revolute">\n'
        f'    <parent link="{parent}"/><child link="{child}"/>\n'
        f'    <origin xyz="{_xyz(*xyz)}" rpy="{_xyz(*rpy)}"/><axis xyz="{_xyz(*axis)}"/>\n'
        f'    <limit lower="0" upper="{_f(upper)}" effort="10" velocity="1"/>\n'
        "  </joint>\n"
    )


def urdf_text(spec: HandSpec) -> str:
    """The URDF of the hand described by ``spec``.

    Links: ``palm`` (the base, its frame is the palm frame, with F3's knuckle housing),
    ``f1_knuckle``, ``f2_knuckle`` (the spread links, GraspIt's link1), ``fK_proximal`` and
    ``fK_distal`` for K = 1, 2, 3. Joints (all revolute, lower limit 0): ``f1_spread``,
    ``f2_spread``, ``fK_proximal``, ``fK_distal``. Every inertial frame coincides with its
    link frame, so PyBullet's base pose is the palm frame.

    Parameters
    ----------
    spec : HandSpec

    Returns
    -------
    str
        The URDF document.
    """
    s = spec
    half_pi = 0.5 * math.pi
    parts = ['<?xml version="1.0"?>\n<robot name="edgeparts_barrett">\n']
    parts.append(_link("palm", s.link_shapes("palm")))
    for finger, sign in (("f1", 1.0), ("f2", -1.0)):
        parts.append(_link(f"{finger}_knuckle", s.link_shapes("knuckle")))
        # local x towards the knuckle (+y of the palm at spread 0); F1 opens about -z.
        parts.append(
            _joint(
                f"{finger}_spread",
                "palm",
                f"{finger}_knuckle",
                (sign * s.spread_offset, 0.0, 0.0),
                (0.0, 0.0, half_pi),
                (0.0, 0.0, -sign),
                s.spread_limit,
            )
        )
    bases = {
        "f1": ("f1_knuckle", (s.knuckle_radius, 0.0, s.axis_height), 0.0),
        "f2": ("f2_knuckle", (s.knuckle_radius, 0.0, s.axis_height), 0.0),
        "f3": ("palm", (0.0, -s.knuckle_radius, s.axis_height), -half_pi),
    }
    for finger in FINGERS:
        parent, origin, yaw = bases[finger]
        parts.append(_link(f"{finger}_proximal", s.link_shapes("proximal")))
        parts.append(_link(f"{finger}_distal", s.link_shapes("distal")))
        # Local x radial (outwards), z the palm normal: turning about -y lifts x towards +z;
        # the proximal link starts proximal_offset above the palm plane (GraspIt: d + 5 deg).
        parts.append(
            _joint(
                f"{finger}_proximal",
                parent,
                f"{finger}_proximal",
                origin,
                (0.0, -s.proximal_offset, yaw),
                (0.0, -1.0, 0.0),
                s.proximal_limit,
            )
        )
        parts.append(
            _joint(
                f"{finger}_distal",
                f"{finger}_proximal",
                f"{finger}_distal",
                (s.proximal_length, 0.0, 0.0),
                (0.0, -s.distal_offset, 0.0),
                (0.0, -1.0, 0.0),
                s.distal_limit,
            )
        )
    parts.append("</robot>\n")
    return "".join(parts)


def write_urdf(spec: HandSpec, path: str | Path) -> Path:
    """Write the hand's URDF (:func:`urdf_text`) to ``path`` atomically.

    Parameters
    ----------
    spec : HandSpec
    path : str or Path

    Returns
    -------
    Path
        The written file.
    """
    return write_text_atomic(path, urdf_text(spec))


class Hand:
    """The Barrett-like hand loaded into a PyBullet client (fixed base, posed kinematically).

    Parameters
    ----------
    client : int
        PyBullet physics client id (``p.connect(p.DIRECT)``).
    spec : HandSpec
        Dimensions and limits.

    Attributes
    ----------
    client : int
    spec : HandSpec
    body : int
        PyBullet body id of the hand.
    palm : int
        Link index of the palm (-1, the base).
    proximal, distal : tuple of 3 int
        Link (= joint) indices of the proximal and distal links of F1, F2, F3.
    spread_joints : tuple of 2 int
        Joint indices of the spread joints of F1 and F2 (= link indices of their knuckle
        housings).
    links : tuple of 9 int
        The links with collision geometry: palm, the knuckles of F1 and F2, then
        (proximal, distal) of F1, F2, F3.
    """

    def __init__(self, client: int, spec: HandSpec | None = None) -> None:
        if isinstance(client, bool) or not isinstance(client, int) or client < 0:
            msg = f"Expected client to be a PyBullet client id (int >= 0), got {client!r}."
            raise InputError(msg)
        if not p.isConnected(physicsClientId=client):
            msg = f"PyBullet client {client} is not connected; create one with p.connect(p.DIRECT)."
            raise InputError(msg)
        self.client = client
        self.spec = HandSpec() if spec is None else spec
        with tempfile.TemporaryDirectory(prefix="edgeparts_hand_") as tmp:
            path = write_urdf(self.spec, Path(tmp) / "barrett.urdf")
            # Implicit cylinders: URDF cylinders otherwise become meshes with a 1 mm margin.
            self.body = p.loadURDF(
                str(path),
                useFixedBase=True,
                flags=p.URDF_USE_IMPLICIT_CYLINDER,
                physicsClientId=client,
            )
        index = {}
        for j in range(p.getNumJoints(self.body, physicsClientId=client)):
            info = p.getJointInfo(self.body, j, physicsClientId=client)
            index[info[1].decode()] = j
        self.palm = -1
        self.proximal = tuple(index[f"{f}_proximal"] for f in FINGERS)
        self.distal = tuple(index[f"{f}_distal"] for f in FINGERS)
        self.spread_joints = (index["f1_spread"], index["f2_spread"])
        pairs = list(zip(self.proximal, self.distal, strict=True))
        self.links = (self.palm, *self.spread_joints, *(k for pair in pairs for k in pair))
        self._finger_of = {link: i for i, pair in enumerate(pairs) for link in pair}
        self._finger_of.update({link: i for i, link in enumerate(self.spread_joints)})

    def finger_of(self, link: int) -> int | None:
        """Finger index (0, 1, 2 for F1, F2, F3) of a link index (F1 and F2 include their
        knuckles), None for the palm (with F3's knuckle housing)."""
        return self._finger_of.get(int(link))

    def set_pose(self, palm2world: object) -> None:
        """Place the palm frame at ``palm2world``.

        Parameters
        ----------
        palm2world : array_like of shape (4, 4), metres
            Rigid transform from the palm frame to the world frame.
        """
        T = check_pose("palm2world", palm2world)
        q_xyzw = xyzw_from_wxyz(quaternion_from_matrix(T[:3, :3]))
        p.resetBasePositionAndOrientation(
            self.body, T[:3, 3].tolist(), q_xyzw.tolist(), physicsClientId=self.client
        )

    def pose(self) -> np.ndarray:
        """The palm frame's pose in the world, ndarray of shape (4, 4), metres."""
        pos, q_xyzw = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        T = np.eye(4)
        T[:3, :3] = matrix_from_quaternion(wxyz_from_xyzw(np.asarray(q_xyzw)))
        T[:3, 3] = pos
        return T

    def set_joints(self, spread: float, proximal: object, distal: object) -> None:
        """Set the joint angles (radians); values outside the limits raise.

        Parameters
        ----------
        spread : float, radians
            Spread of F1 and F2, in [0, spec.spread_limit].
        proximal : array_like of shape (3,), radians
            Proximal joints of F1, F2, F3, each in [0, spec.proximal_limit].
        distal : array_like of shape (3,), radians
            Distal joints (beyond the fixed offset), each in [0, spec.distal_limit].
        """
        s = float(spread)
        if not 0.0 <= s <= self.spec.spread_limit:
            msg = f"Expected spread in [0, {self.spec.spread_limit:.6g}] radians, got {spread!r}."
            raise InputError(msg)
        qp = _check_joints("proximal", proximal, self.spec.proximal_limit)
        qd = _check_joints("distal", distal, self.spec.distal_limit)
        c = self.client
        for j in self.spread_joints:
            p.resetJointState(self.body, j, s, physicsClientId=c)
        for k in range(3):
            p.resetJointState(self.body, self.proximal[k], float(qp[k]), physicsClientId=c)
            p.resetJointState(self.body, self.distal[k], float(qd[k]), physicsClientId=c)

    def joints(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Current (spread, proximal (3,), distal (3,)) joint angles in radians."""
        c = self.client
        spread = p.getJointState(self.body, self.spread_joints[0], physicsClientId=c)[0]
        qp = [p.getJointState(self.body, j, physicsClientId=c)[0] for j in self.proximal]
        qd = [p.getJointState(self.body, j, physicsClientId=c)[0] for j in self.distal]
        return float(spread), np.array(qp), np.array(qd)

    def closest_points(self, body: int, radius: float, link: int | None = None) -> list[tuple]:
        """PyBullet's closest points between the hand (link ``link`` or all) and ``body``.

        Parameters
        ----------
        body : int
            PyBullet body id.
        radius : float, metres
            Query radius; pairs farther apart are not reported. Against a concave mesh
            PyBullet reports one point per triangle inside the radius: keep it small.
        link : int, optional
            One hand link index; all links when None.

        Returns
        -------
        list of tuple
            ``getClosestPoints`` rows (A = the hand, B = ``body``).
        """
        if link is None:
            return p.getClosestPoints(self.body, body, radius, physicsClientId=self.client)
        return p.getClosestPoints(
            self.body, body, radius, linkIndexA=link, physicsClientId=self.client
        )

    def min_distance(self, body: int, radius: float, link: int | None = None) -> float:
        """Smallest signed distance (metres, negative = penetration) to ``body``.

        Returns ``inf`` when nothing is within ``radius``; see :meth:`closest_points`.
        """
        points = self.closest_points(body, radius, link)
        return min((row[8] for row in points), default=math.inf)

    def in_collision(self, body: int, margin: float = 0.0) -> bool:
        """Whether any hand link is closer to ``body`` than ``margin`` (metres).

        With ``margin = 0`` this is penetration (a signed distance < 0); touching is not a
        collision.
        """
        if not (math.isfinite(margin) and margin >= 0.0):
            msg = f"Expected margin to be a finite number >= 0 (metres), got {margin!r}."
            raise InputError(msg)
        return self.min_distance(body, margin) < margin

    def remove(self) -> None:
        """Remove the hand's body from the client."""
        p.removeBody(self.body, physicsClientId=self.client)


def _check_joints(name: str, values: object, upper: float) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (3,):
        msg = f"Expected {name} joint angles with shape (3,), got {arr.shape}."
        raise InputError(msg)
    if not (np.isfinite(arr).all() and (arr >= 0.0).all() and (arr <= upper).all()):
        msg = f"Expected {name} joint angles in [0, {upper:.6g}] radians, got {arr.tolist()}."
        raise InputError(msg)
    return arr
