"""Trajectories as in the paper's Fig. 2: desired dotted red, current blue, earlier thin grey,
the learned one thick black. All nodes hang under one frame posed base -> world."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import viser
import viser.transforms as vtf

from server.learning.validation import FloatArray

RED = (220, 30, 30)
BLUE = (30, 90, 230)
GREY = (150, 150, 150)
BLACK = (0, 0, 0)
#: Line widths [px] and dot size [m]: widths in screen units stay legible at any zoom.
THIN_PX, CURRENT_PX, LEARNED_PX = 1.5, 5.0, 8.0
#: The learned line while another iteration is picked: thinner than the picked blue one, so
#: an iteration that tracks nearly as well (per-step learning improves the very first
#: execution) still shows on top of it.
LEARNED_BEHIND_PX = 2.5
DOT_M = 0.003
#: Spacing of the desired path's dots [m]: 3x their size, so they read as dotted, not a line.
DOT_SPACING_M = 3.0 * DOT_M


def segments(path_m: FloatArray) -> FloatArray:
    """A polyline Shape (n, 3) as line segments Shape (n - 1, 2, 3)."""
    return np.stack([path_m[:-1], path_m[1:]], axis=1)


def dots(path_m: FloatArray, spacing_m: float = DOT_SPACING_M) -> FloatArray:
    """Points every ``spacing_m`` of arc length along a polyline Shape (n, 3), ends included."""
    arc_m = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path_m, axis=0), axis=1))])
    if arc_m[-1] < spacing_m:
        return path_m[[0, -1]]
    stations = np.linspace(0.0, arc_m[-1], int(arc_m[-1] / spacing_m) + 1)
    return np.stack([np.interp(stations, arc_m, path_m[:, k]) for k in range(3)], axis=1)


class PathLayer:
    def __init__(
        self, server: viser.ViserServer, base_position_m: FloatArray, base_rotation: FloatArray
    ) -> None:
        self._server = server
        self.root = server.scene.add_frame(
            "/paths",
            show_axes=False,
            position=np.asarray(base_position_m, dtype=np.float64),
            wxyz=vtf.SO3.from_matrix(np.asarray(base_rotation, dtype=np.float64)).wxyz,
        )
        self.drawn: set[str] = set()

    def _lines(self, name: str, paths: Sequence[FloatArray], color, width_px: float) -> None:
        node = f"/paths/{name}"
        usable = [p for p in paths if p.shape[0] >= 2]
        if not usable:
            if name in self.drawn:
                self._server.scene.remove_by_name(node)
                self.drawn.discard(name)
            return
        # one node for all paths of a kind: one message per redraw however many iterations
        self._server.scene.add_line_segments(
            node,
            np.concatenate([segments(p) for p in usable]).astype(np.float32),
            color,
            thickness=width_px,
            thickness_units="screen",
        )
        self.drawn.add(name)

    def draw(
        self,
        desired_m: FloatArray,
        *,
        current: FloatArray | None,
        earlier: Sequence[FloatArray] = (),
        learned: FloatArray | None = None,
    ) -> None:
        """Paths Shape (n, 3) [m], base frame. ``learned`` None: not learned (yet)."""
        with self._server.atomic():
            self._server.scene.add_point_cloud(
                "/paths/desired",
                dots(desired_m).astype(np.float32),
                RED,
                point_size=DOT_M,
                point_shape="circle",
                point_shading="flat",
            )
            self.drawn.add("desired")
            self._lines("earlier", list(earlier), GREY, THIN_PX)
            learned_px = LEARNED_PX if current is None else LEARNED_BEHIND_PX
            self._lines("learned", [] if learned is None else [learned], BLACK, learned_px)
            self._lines("current", [] if current is None else [current], BLUE, CURRENT_PX)
