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
    view_direction,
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


def far_reach(robot_name: str = "coman_arm", n: int = 30) -> np.ndarray:
    """A second movement's desired path, 20-34 cm from :func:`reach`'s start: out of the
    frame of a camera aimed at the robot and :func:`reach` alone."""
    start = load_robot(robot_name).home_ee_position_m() + np.array([0.2, -0.1, 0.1])
    return start + np.linspace(0.0, 1.0, n)[:, None] * np.array([0.14, 0.0, 0.0])


def spread_in_visible_image(px: np.ndarray, image_px) -> np.ndarray:
    """``px`` Shape (k, 2) relative to the centre of the image left of the GUI panel, in
    units of FILL of its half width / half height: inside FILL where |value| <= 1."""
    w, h = image_px
    half = np.array([(w - PANEL_PX) / 2.0, h / 2.0])
    return (px - half) / (half * FILL)


@pytest.mark.parametrize("image_px", [DEFAULT_IMAGE_PX, (1920.0, 1080.0), (800.0, 900.0)])
def test_an_expand_jobs_camera_frames_every_movements_path(image_px):
    from tests.e2e.viewer_pixels import FILL_SHARE

    robot = load_robot("coman_arm")
    near, far = reach("coman_arm"), far_reach()
    server = FakeServer()
    director = CameraDirector(server)  # type: ignore[arg-type]
    page = server.join(1)
    page.camera.image_width, page.camera.image_height = image_px
    # aimed at the first movement alone (as before), the second one's path is cut off
    director.aim(*scene_points(robot, near), force=False)
    first_only = CameraPose(page.camera.position.copy(), page.camera.look_at.copy())
    far_px = project(first_only, robot.base_to_world(far), image_px)
    assert np.abs(spread_in_visible_image(far_px, image_px)).max() > 1.5
    # aimed at both: the robot and every point of both paths inside FILL of the visible image
    points, _ = scene_points(robot, [near, far])
    director.aim(*scene_points(robot, [near, far]), force=False)
    pose = CameraPose(page.camera.position.copy(), page.camera.look_at.copy())
    spread = spread_in_visible_image(project(pose, points, image_px), image_px)
    assert np.abs(spread).max() <= 1.0 + 1e-6, spread
    for path in (near, far):
        path_spread = spread_in_visible_image(
            project(pose, robot.base_to_world(path), image_px), image_px
        )
        assert np.abs(path_spread).max() <= 1.0 + 1e-6
    # tight, and the content's share of the visible width and height in the browser tests'
    # bounds (their FILL_SHARE): neither a speck nor cut off
    assert max(min(spread[:, k].max(), -spread[:, k].min()) for k in (0, 1)) > 0.99
    px = project(pose, points, image_px)
    w, h = image_px
    shares = np.ptp(px, axis=0) / [w - PANEL_PX, h]
    assert np.all((FILL_SHARE[0] <= shares) & (shares <= FILL_SHARE[1])), shares
    # the direction is the first movement's: the camera sits on the same side
    first_side = first_only.position - first_only.look_at
    side = pose.position - pose.look_at
    assert np.allclose(first_side / np.linalg.norm(first_side), side / np.linalg.norm(side))


def test_a_learn_jobs_framing_is_unchanged():
    robot = load_robot("coman_arm")
    desired = reach("coman_arm")
    # what scene_points computed before it took several paths
    path_world = robot.base_to_world(desired)
    before_points = np.concatenate([robot_points_world(robot), path_world])
    before = frame_view(before_points, view_direction(path_world, robot.base_pose[0]))
    for paths in (desired, [desired]):
        points, direction = scene_points(robot, paths)
        assert np.array_equal(points, before_points)
        pose = CameraDirector(FakeServer()).aim(points, direction, force=False)  # type: ignore[arg-type]
        assert np.array_equal(pose.position, before.position)
        assert np.array_equal(pose.look_at, before.look_at)


def movement_frame(robot, job_id: str, plan_index: int, iteration: int, desired_m):
    from web_viewer.provider import IterationFrame

    n = len(desired_m)
    return IterationFrame(
        job_id=job_id,
        plan_index=plan_index,
        iteration=iteration,
        e_p=0.1,
        mean_error_m=0.001,
        times_s=np.arange(n) * 0.01,
        path_m=desired_m,
        qpos=np.tile(robot.make_data().qpos, (n, 1)),
        desired_m=desired_m,
        tp_w=np.zeros((robot.dof, 3)),
        tp_tau_s=1.0,
        tp_alpha_s=1.0,
    )


def test_live_view_reaims_an_untouched_camera_when_a_movement_leaves_the_box():
    from tests.utils import free_port
    from web_viewer import InMemoryProvider, LiveView
    from web_viewer.provider import JobSummary

    robot = load_robot("coman_arm")
    near, far = reach("coman_arm"), far_reach()
    inside = near + np.array([0.0, -0.05, 0.0])  # a third movement inside the framed box
    provider = InMemoryProvider()
    view = LiveView(provider, port=free_port())
    try:
        server = FakeServer()
        view.camera = CameraDirector(server)  # type: ignore[arg-type]
        untouched, moved = server.join(1), server.join(2)

        def add(plan_index: int, iteration: int, desired) -> None:
            frame = movement_frame(robot, "expand-1", plan_index, iteration, desired)
            provider.add(JobSummary("expand-1", "coman_arm", "running", iteration), frame)

        add(0, 0, near)
        view.poll_once()
        first = CameraPose(untouched.camera.position.copy(), untouched.camera.look_at.copy())
        expected = frame_view(*scene_points(robot, near, robot_points_world(robot)))
        assert np.allclose(first.position, expected.position)
        assert np.allclose(moved.camera.look_at, first.look_at)
        moved.camera.position = moved.camera.position + np.array([0.0, 0.0, 0.05])  # orbits
        moved_at = moved.camera.position.copy()
        add(1, 0, inside)
        view.poll_once()  # inside the box: nobody re-aimed
        assert np.array_equal(untouched.camera.position, first.position)
        add(2, 0, far)
        view.poll_once()  # outside: the untouched page frames every path, the moved one stays
        both = [near, inside, far]
        points = scene_points(robot, both)[0]
        spread = spread_in_visible_image(
            project(CameraPose(untouched.camera.position, untouched.camera.look_at), points),
            DEFAULT_IMAGE_PX,
        )
        assert np.abs(spread).max() <= 1.0 + 1e-6
        assert not np.allclose(untouched.camera.position, first.position)
        assert np.array_equal(moved.camera.position, moved_at)
        # picking another movement does not move the camera: every path is framed already
        at = untouched.camera.position.copy()
        view._pick_plan(2)
        view.poll_once()
        assert view.controls.plan.value == "2"
        assert np.array_equal(untouched.camera.position, at)
    finally:
        view.server.stop()
