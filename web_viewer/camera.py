"""Where the live view's camera starts: beside the desired path, above, away from the arm."""

from __future__ import annotations

import numpy as np
import viser

from server.learning.robots import Robot
from server.learning.validation import FloatArray

#: Camera elevation above the desired path's side [rad].
CAMERA_ELEVATION_RAD = np.deg2rad(50.0)


def aim_camera(server: viser.ViserServer, robot: Robot, desired_m: FloatArray) -> None:
    """Look at the desired path Shape (k, 3) [m] (base frame) from its side, above, away
    from the robot's base (so the arm does not hide it), for new and connected clients."""
    path_world = robot.base_to_world(desired_m)
    look_at = path_world.mean(axis=0)
    side = np.cross(path_world[-1] - path_world[0], [0.0, 0.0, 1.0])
    if np.linalg.norm(side) < 1e-6:  # a vertical or closed path: any horizontal side
        side = np.array([0.0, -1.0, 0.0])
    side /= np.linalg.norm(side)
    if np.dot(side, look_at - robot.base_pose[0]) < 0.0:
        side = -side
    direction = np.cos(CAMERA_ELEVATION_RAD) * side
    direction[2] += np.sin(CAMERA_ELEVATION_RAD)
    span_m = float(np.ptp(path_world, axis=0).max())
    position = look_at + max(0.3, 2.2 * span_m) * direction
    server.initial_camera.look_at = look_at
    server.initial_camera.position = position
    for client in server.get_clients().values():
        client.camera.look_at = look_at
        client.camera.position = position
