"""Where the live view's camera starts: the robot, its scene and the desired paths in frame.

:func:`frame_view` is numpy only: a pinhole camera (vertical field of view ``fov_rad``)
looking at the points from the side of the path away from the robot's base, above it, at
the least distance where every point lies inside ``fill`` of the visible image. The GUI
panel floats over the canvas' right edge, so the visible image is the part left of it and
the camera's look-at point (the image centre) sits right of the points by as much.
:class:`CameraDirector` applies it to a server's clients without undoing a user's moves.
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import viser

from server.learning.robots import Robot
from server.learning.validation import FloatArray
from web_viewer.geometry import geom_meshes

ELEVATION_RAD = np.deg2rad(35.0)
#: Turned off the path's normal so the arm's depth reads (a 3/4 view, not a front one).
AZIMUTH_RAD = np.deg2rad(30.0)
#: viser's default vertical field of view [rad] (three.js' 75 degrees).
FOV_RAD = np.deg2rad(75.0)
#: Width of viser's floating GUI panel with its margin [px] (control_width "medium").
PANEL_PX = 340.0
#: Canvas assumed for a client not seen yet (new clients, "Reset View") [px].
DEFAULT_IMAGE_PX = (1024.0, 640.0)
#: Share of the visible image's half width / half height the points may span.
FILL = 0.7
#: A client's camera within this of where it was put has not been moved by its user [m].
MOVED_TOLERANCE_M = 1e-3


@dataclass(frozen=True)
class CameraPose:
    """World frame [m], Shape (3,) each."""

    position: FloatArray
    look_at: FloatArray

    def metres_per_px(
        self, height_px: float = DEFAULT_IMAGE_PX[1], fov_rad: float = FOV_RAD
    ) -> float:
        """Size of one pixel at the look-at point's distance [m/px]."""
        distance_m = float(np.linalg.norm(self.position - self.look_at))
        return 2.0 * distance_m * float(np.tan(fov_rad / 2.0)) / height_px


def robot_points_world(robot: Robot) -> FloatArray:
    """Corners of every drawn geom's box (scene bodies included) at the home posture, world
    frame. Shape (8 G, 3) [m]."""
    data = robot.make_data()
    corners = []
    for mesh in geom_meshes(robot.model):
        low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
        box = np.array(list(itertools.product(*zip(low, high, strict=True))))
        rotation = data.geom_xmat[mesh.geom_id].reshape(3, 3)
        corners.append(box @ rotation.T + data.geom_xpos[mesh.geom_id])
    return np.concatenate(corners) if corners else np.zeros((0, 3))


def view_direction(path_world: FloatArray, base_world: FloatArray) -> FloatArray:
    """Unit vector from the look-at point to the camera: beside the path, away from the
    base, turned by :data:`AZIMUTH_RAD` and raised by :data:`ELEVATION_RAD`. Shape (3,)."""
    side = np.cross(path_world[-1] - path_world[0], [0.0, 0.0, 1.0])
    if np.linalg.norm(side) < 1e-6:  # a vertical or closed path: any horizontal side
        side = np.array([0.0, -1.0, 0.0])
    side /= np.linalg.norm(side)
    if np.dot(side, path_world.mean(axis=0) - base_world) < 0.0:
        side = -side
    c, s = np.cos(AZIMUTH_RAD), np.sin(AZIMUTH_RAD)
    side = np.array([c * side[0] - s * side[1], s * side[0] + c * side[1], 0.0])
    return np.array([*(np.cos(ELEVATION_RAD) * side[:2]), np.sin(ELEVATION_RAD)])


def _shift_range(
    lateral: FloatArray, toward: FloatArray, distance: float, low: float, high: float, tan: float
) -> tuple[float, float]:
    """The look-at shifts along one image axis that put every point's normalized image
    coordinate (lateral - shift) / ((distance - toward) tan) within [low, high]."""
    depth = distance - toward
    return float(np.max(lateral - high * tan * depth)), float(np.min(lateral - low * tan * depth))


def frame_view(
    points_world: FloatArray,
    direction: FloatArray,
    *,
    image_px: tuple[float, float] = DEFAULT_IMAGE_PX,
    fov_rad: float = FOV_RAD,
    fill: float = FILL,
) -> CameraPose:
    """The nearest pose that shows ``points_world`` Shape (k, 3) [m] from ``direction``
    (unit, look-at to camera), each point inside ``fill`` of the image left of the GUI panel.

    For a distance D, the look-at shifts (a, b) along the image's right and up axes that
    keep every point in frame form an interval per axis that widens with D: the least D
    whose intervals are not empty (bisection) is the tightest framing, and the shifts there
    centre the points in the visible part."""
    width_px, height_px = image_px
    tan_v = float(np.tan(fov_rad / 2.0))
    tan_h = tan_v * width_px / height_px
    # visible part of the image in normalized x: [-1, right]; its centre and half width
    right = 1.0 - 2.0 * min(PANEL_PX / width_px, 0.5)
    centre_x, half_x = (right - 1.0) / 2.0, (right + 1.0) / 2.0
    x_range = (centre_x - half_x * fill, centre_x + half_x * fill, tan_h)
    y_range = (-fill, fill, tan_v)
    middle = (points_world.min(axis=0) + points_world.max(axis=0)) / 2.0
    d = direction / np.linalg.norm(direction)
    r = np.cross(-d, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, -d)
    q = points_world - middle
    toward, x, y = q @ d, q @ r, q @ u

    def gaps(distance: float) -> tuple[tuple[float, float], tuple[float, float]]:
        return _shift_range(x, toward, distance, *x_range), _shift_range(
            y, toward, distance, *y_range
        )

    def fits(distance: float) -> bool:
        (a0, a1), (b0, b1) = gaps(distance)
        return a0 <= a1 and b0 <= b1

    near = float(toward.max()) + 0.05  # every point at least 5 cm in front of the camera
    far = near + 1.0
    while not fits(far):
        far *= 2.0
    for _ in range(50):  # to well below a micrometre
        mid = (near + far) / 2.0
        near, far = (near, mid) if fits(mid) else (mid, far)
    (a0, a1), (b0, b1) = gaps(far)
    look_at = middle + r * (a0 + a1) / 2.0 + u * (b0 + b1) / 2.0
    return CameraPose(position=look_at + far * d, look_at=look_at)


class CameraDirector:
    """Aims each client's camera at a scene (robot points plus paths, world frame): new
    clients at once for their own canvas size, connected ones when the scene changes,
    unless their user moved the camera since it was last put (``force``: aim them too)."""

    def __init__(self, server: viser.ViserServer) -> None:
        self._server = server
        self._lock = threading.Lock()
        self._scene: tuple[FloatArray, FloatArray] | None = None  # (points, direction)
        self._put: dict[int, CameraPose] = {}  # client id -> the pose last put there
        # Set the initial camera now, before any client connects. viser's client resets its
        # camera to the initial one, after the messages of that batch, the first time the
        # server sets it while the page is open: the first aim() would undo its own
        # per-client pose, leaving a page opened before the first job framed for
        # DEFAULT_IMAGE_PX, not its own canvas (cut off on a taller one). Set from the start,
        # it resets once, when the page mounts, and later values only move "Reset View".
        initial = server.initial_camera
        initial.position, initial.look_at = initial.position, initial.look_at
        server.on_client_connect(self._on_connect)

    def aim(self, points_world: FloatArray, direction: FloatArray, *, force: bool) -> CameraPose:
        """Aim at ``points_world`` Shape (p, 3) [m] from ``direction``; returns the pose for
        the default canvas (the "Reset View" one)."""
        with self._lock:
            self._scene = (points_world, direction)
            pose = frame_view(points_world, direction)
            initial = self._server.initial_camera
            initial.position, initial.look_at = pose.position, pose.look_at  # "Reset View"
            for client in self._server.get_clients().values():
                if force or not self._moved(client):
                    self._put_on(client)
        return pose

    def covers(self, points_world: FloatArray) -> bool:
        """Whether every point of ``points_world`` Shape (k, 3) [m] lies in the box (axis
        aligned, world frame) of the points last aimed at; False before any aim."""
        with self._lock:
            if self._scene is None:
                return False
            aimed = self._scene[0]
            low, high = aimed.min(axis=0), aimed.max(axis=0)
            return bool(np.all(points_world >= low) and np.all(points_world <= high))

    def _on_connect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            if self._scene is not None:
                self._put_on(client)

    def _moved(self, client: viser.ClientHandle) -> bool:
        put = self._put.get(client.client_id)
        if put is None:  # connected before any scene: still at viser's default camera
            return False
        camera = client.camera
        return bool(
            np.linalg.norm(camera.position - put.position) > MOVED_TOLERANCE_M
            or np.linalg.norm(camera.look_at - put.look_at) > MOVED_TOLERANCE_M
        )

    def _put_on(self, client: viser.ClientHandle) -> None:
        assert self._scene is not None
        camera = client.camera
        size = (float(camera.image_width), float(camera.image_height))
        pose = frame_view(*self._scene, image_px=size if min(size) > 0 else DEFAULT_IMAGE_PX)
        # position first: viser's position setter drags look_at along by the same offset
        camera.position = pose.position
        camera.look_at = pose.look_at
        self._put[client.client_id] = pose


def scene_points(
    robot: Robot,
    desired_m: FloatArray | Sequence[FloatArray],
    robot_points: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """(robot, scene and desired paths: points Shape (p, 3), world frame; the view direction
    Shape (3,), from the first path). ``desired_m``: one path Shape (k, 3) [m] base frame, or
    several (a job's movements, each Shape (k_i, 3)). ``robot_points``: the robot's
    :func:`robot_points_world`, when the caller keeps it (it never changes)."""
    paths = [desired_m] if isinstance(desired_m, np.ndarray) else list(desired_m)
    paths_world = [robot.base_to_world(path) for path in paths]
    if robot_points is None:
        robot_points = robot_points_world(robot)
    points = np.concatenate([robot_points, *paths_world])
    return points, view_direction(paths_world[0], robot.base_pose[0])
