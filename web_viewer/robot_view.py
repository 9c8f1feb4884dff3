"""A MuJoCo model drawn in viser: one frame per body, its geoms as meshes under it.

``opacity`` < 1 ghosts the robot so the paths its own links cover stay visible.

``RobotView(server, model, name=...).show(qpos)`` runs forward kinematics and moves only the
bodies that can move, so a pose update costs one position + one orientation per moving body;
the pose already shown (a replay's hold, a paused one) costs no message and no wake-up of
viser's event loop, which in-process learning pays for in GIL hand-offs.
"""

from __future__ import annotations

import mujoco
import numpy as np
import viser
from numpy.typing import ArrayLike

from server.learning.errors import InvalidInputError
from web_viewer.geometry import geom_meshes


class RobotView:
    def __init__(
        self, server: viser.ViserServer, model: mujoco.MjModel, *, name: str, opacity: float = 1.0
    ) -> None:
        self.server = server
        self.model = model
        self.root_name = f"/robots/{name}"
        self._data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, self._data)
        self.root = server.scene.add_frame(self.root_name, show_axes=False)
        meshes = geom_meshes(model)
        bodies = sorted({mesh.body_id for mesh in meshes})
        self._frames = {
            b: server.scene.add_frame(
                f"{self.root_name}/body{b}",
                show_axes=False,
                position=self._data.xpos[b].copy(),
                wxyz=self._data.xquat[b].copy(),
            )
            for b in bodies
        }
        self.geom_handles = [
            server.scene.add_mesh_simple(
                f"{self.root_name}/body{mesh.body_id}/geom{mesh.geom_id}",
                mesh.vertices,
                mesh.faces,
                color=np.round(255.0 * mesh.rgba[:3]).astype(np.uint8),
                opacity=float(mesh.rgba[3] * opacity) if mesh.rgba[3] * opacity < 1.0 else None,
                position=model.geom_pos[mesh.geom_id].copy(),
                wxyz=model.geom_quat[mesh.geom_id].copy(),
            )
            for mesh in meshes
        ]
        # Bodies welded to the world (weldid 0) never move: placed once above.
        self._moving = [b for b in bodies if model.body_weldid[b] != 0]
        self._shown: np.ndarray | None = None  # the qpos last sent

    @property
    def visible(self) -> bool:
        return bool(self.root.visible)

    @visible.setter
    def visible(self, value: bool) -> None:
        self.root.visible = value

    def show(self, qpos: ArrayLike) -> None:
        """Pose the robot at joint positions ``qpos`` Shape (nq,)."""
        q = np.asarray(qpos, dtype=np.float64)
        if q.shape != (self.model.nq,):
            raise InvalidInputError("qpos", f"expected shape ({self.model.nq},), got {q.shape}")
        if self._shown is not None and np.array_equal(q, self._shown):
            return
        self._shown = q.copy()
        self._data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self._data)
        with self.server.atomic():
            for b in self._moving:
                frame = self._frames[b]
                frame.position = self._data.xpos[b]
                frame.wxyz = self._data.xquat[b]

    def body_positions_m(self) -> dict[int, np.ndarray]:
        """World positions of the drawn bodies as last sent [m] (for tests)."""
        return {b: np.array(frame.position) for b, frame in self._frames.items()}
