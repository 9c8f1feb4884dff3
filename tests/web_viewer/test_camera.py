"""The initial camera frames the robot, its scene and the desired path (issue 13)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from server.learning.robots import load_robot
from web_viewer.camera import (
    DEFAULT_IMAGE_PX,
    FILL,
    FOV_RAD,
    PANEL_PX,
    CameraDirector,
    CameraPose,
    frame_view,
    robot_points_world,
    scene_points,
)


def project(pose: CameraPose, points: np.ndarray, image_px=DEFAULT_IMAGE_PX) -> np.ndarray:
    """Pixel coordinates (x right, y down) of ``points`` Shape (k, 3) for a z-up pinhole
    camera at ``pose`` with viser's field of view. Shape (k, 2) [px]."""
    w, h = image_px
    forward = pose.look_at - pose.position
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    q = points - pose.position
    depth = q @ forward
    assert np.all(depth > 0.0)  # every point in front of the camera
    tan_v = np.tan(FOV_RAD / 2.0)
    x = w / 2.0 * (1.0 + (q @ right) / (depth * tan_v * w / h))
    y = h / 2.0 * (1.0 - (q @ up) / (depth * tan_v))
    return np.column_stack([x, y])


def reach(robot_name: str, offset_m=(0.0, 0.14, 0.0), n: int = 30) -> np.ndarray:
    robot = load_robot(robot_name)
    start = robot.home_ee_position_m()
    return start + np.linspace(0.0, 1.0, n)[:, None] * np.asarray(offset_m)


@pytest.mark.parametrize("image_px", [DEFAULT_IMAGE_PX, (1920.0, 1080.0), (800.0, 900.0)])
@pytest.mark.parametrize("robot_name", ["coman_arm", "coman_arm_hammer", "coman_arm_obstacle"])
def test_robot_and_path_fill_the_image_left_of_the_panel(robot_name, image_px):
    robot = load_robot(robot_name)
    desired = reach(robot_name)
    points, direction = scene_points(robot, desired)
    pose = frame_view(points, direction, image_px=image_px)
    px = project(pose, points, image_px)
    w, h = image_px
    visible_w = w - PANEL_PX
    # inside FILL of the visible part (1e-6: the bisection's tolerance), and tight: the
    # widest extent reaches that bound within 1 %, on both sides of the tight axis
    centre = np.array([visible_w / 2.0, h / 2.0])
    half = np.array([visible_w / 2.0, h / 2.0]) * FILL
    spread = (px - centre) / half
    assert np.abs(spread).max() <= 1.0 + 1e-6, spread
    tight = [min(spread[:, k].max(), -spread[:, k].min()) for k in (0, 1)]
    assert max(tight) > 0.99, tight
    # the path is not a speck: it spans > 5 % of the visible width or height (7 % on a
    # 1920 x 1080 canvas, where the robot's height sets the distance)
    path_px = project(pose, robot.base_to_world(desired), image_px)
    assert (np.ptp(path_px, axis=0) / [visible_w, h]).max() > 0.05


def test_scene_points_hold_the_table_hammer_and_obstacle():
    for name, bodies in [
        ("coman_arm_hammer", ("table", "hammer_head", "hammer_handle")),
        ("coman_arm_obstacle", ("obstacle",)),
    ]:
        robot = load_robot(name)
        points = robot_points_world(robot)
        data = robot.make_data()
        for body in bodies:
            centre = data.xpos[robot.model.body(body).id]
            low, high = points.min(axis=0), points.max(axis=0)
            assert np.all(low <= centre) and np.all(centre <= high), body
    bare = robot_points_world(load_robot("coman_arm"))
    table = robot_points_world(load_robot("coman_arm_hammer"))
    assert table.shape[0] == bare.shape[0] + 8 * 3  # handle, head, table: 8 corners each


class FakeCamera:
    """What CameraDirector reads and writes of a viser client's camera."""

    def __init__(self) -> None:
        self.position = np.array([3.0, 3.0, 3.0])  # viser's default
        self.look_at = np.zeros(3)
        self.image_width, self.image_height = 1024, 640


class FakeInitialCamera:
    """viser's initial camera: every assignment is broadcast to the connected pages."""

    def __init__(self) -> None:
        self.__dict__.update(position=np.array([3.0, 3.0, 3.0]), look_at=np.zeros(3), sent=[])

    def __setattr__(self, name: str, value) -> None:
        self.sent.append(name)
        super().__setattr__(name, value)


class FakeServer:
    def __init__(self) -> None:
        self.initial_camera = FakeInitialCamera()
        self.clients: dict[int, SimpleNamespace] = {}
        self.connect = None

    def on_client_connect(self, callback) -> None:
        self.connect = callback

    def get_clients(self) -> dict[int, SimpleNamespace]:
        return self.clients

    def join(self, client_id: int) -> SimpleNamespace:
        client = SimpleNamespace(client_id=client_id, camera=FakeCamera())
        self.clients[client_id] = client
        self.connect(client)
        return client


def test_director_aims_new_clients_and_leaves_a_moved_camera_alone():
    robot = load_robot("coman_arm")
    server = FakeServer()
    director = CameraDirector(server)  # type: ignore[arg-type]
    # Set before any page connects, to viser's default view: a page open when the first
    # aim sets it would reset its own camera to it (see CameraDirector.__init__).
    assert server.initial_camera.sent == ["position", "look_at"]
    assert np.array_equal(server.initial_camera.position, [3.0, 3.0, 3.0])
    early = server.join(1)  # before any scene: keeps viser's default until one is aimed
    assert np.array_equal(early.camera.position, [3.0, 3.0, 3.0])
    pose = director.aim(*scene_points(robot, reach("coman_arm")), force=False)
    assert np.allclose(server.initial_camera.position, pose.position)  # "Reset View"
    assert np.allclose(early.camera.position, pose.position)
    assert np.allclose(early.camera.look_at, pose.look_at)
    late = server.join(2)
    assert np.allclose(late.camera.look_at, pose.look_at)
    late.camera.position = late.camera.position + np.array(
        [0.0, 0.0, 0.05]
    )  # its user orbits: 5 cm
    # another job on the same robot: the untouched camera follows, the moved one stays
    other = director.aim(*scene_points(robot, reach("coman_arm", (0.1, 0.0, 0.0))), force=False)
    assert np.allclose(early.camera.look_at, other.look_at)
    assert not np.allclose(late.camera.look_at, other.look_at)
    director.aim(*scene_points(robot, reach("coman_arm")), force=True)  # another robot
    assert np.allclose(late.camera.look_at, pose.look_at)
    assert pose.metres_per_px() > 0.0
