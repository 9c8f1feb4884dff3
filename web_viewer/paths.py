"""Trajectories as in the paper's Fig. 2: desired dotted red, current blue, earlier thin grey,
the learned one thick black; beyond the paper, a finished job's last execution that did not
converge thick purple and the points where contacts began orange. All nodes hang under one
frame posed base -> world; a node whose content is unchanged since it was last sent is not
sent again (most redraws while following live change only the current and earlier paths)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import viser
import viser.transforms as vtf

from server.learning.validation import FloatArray
from web_viewer.frames import PathSet

RED = (220, 30, 30)
BLUE = (30, 90, 230)
GREY = (150, 150, 150)
BLACK = (0, 0, 0)
PURPLE = (150, 40, 200)
ORANGE = (255, 140, 0)
#: Line widths [px] and dot size [m]: widths in screen units stay legible at any zoom.
THIN_PX, CURRENT_PX, LEARNED_PX = 1.5, 5.0, 8.0
#: The learned line while another iteration is picked: thinner than the picked blue one, so
#: an iteration that tracks nearly as well (per-step learning improves the very first
#: execution) still shows on top of it.
LEARNED_BEHIND_PX = 2.5
DOT_M = 0.003
#: The dots' size where the camera starts [px]: wider than the learned line, which lies on
#: the desired path once learned and would hide smaller dots.
DOT_PX = 8.0
#: Spacing of the desired path's dots [m]: 3x their size, so they read as dotted, not a line.
DOT_SPACING_M = 3.0 * DOT_M
#: Contact markers [m]: larger than the path lines, so an impact reads at a glance, and
#: wider than the 27 mm face of the shipped hammer, which rests on its marker after the
#: strike (at 12 mm the replay hid it for the hold, and a screenshot could miss it).
CONTACT_M = 0.035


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
        #: per node drawn: its data and style as last sent
        self._sent: dict[str, tuple[np.ndarray, tuple[object, ...]]] = {}
        #: desired path dot size [m]; :meth:`size_dots` fits it to the camera's distance
        self.dot_m = DOT_M
        #: contact markers as last drawn, base frame [m]. Shape (c, 3)
        self.contacts_m: FloatArray = np.zeros((0, 3))

    def size_dots(self, metres_per_px: float) -> None:
        """Dots of :data:`DOT_PX` at a camera that shows ``metres_per_px`` [m/px]."""
        self.dot_m = max(DOT_M, DOT_PX * metres_per_px)

    def _remove(self, name: str) -> None:
        if name in self.drawn:
            self._server.scene.remove_by_name(f"/paths/{name}")
            self.drawn.discard(name)
            self._sent.pop(name, None)

    def _unchanged(self, name: str, data: np.ndarray, style: tuple[object, ...]) -> bool:
        """Whether node ``name`` was last sent with this data and style; records it if not."""
        sent = self._sent.get(name)
        if sent is not None and sent[1] == style and np.array_equal(sent[0], data):
            return True
        self._sent[name] = (data, style)
        return False

    def _lines(self, name: str, paths: Sequence[FloatArray], color, width_px: float) -> None:
        usable = [p for p in paths if p.shape[0] >= 2]
        if not usable:
            self._remove(name)
            return
        # one node for all paths of a kind: one message per redraw however many iterations
        data = np.concatenate([segments(p) for p in usable]).astype(np.float32)
        if self._unchanged(name, data, (color, width_px)):
            return
        self._server.scene.add_line_segments(
            f"/paths/{name}", data, color, thickness=width_px, thickness_units="screen"
        )
        self.drawn.add(name)

    def _points(self, name: str, points: FloatArray, color, size_m: float) -> None:
        if points.shape[0] == 0:
            self._remove(name)
            return
        data = points.astype(np.float32)
        if self._unchanged(name, data, (color, size_m)):
            return
        self._server.scene.add_point_cloud(
            f"/paths/{name}",
            data,
            color,
            point_size=size_m,
            point_shape="circle",
            point_shading="flat",
        )
        self.drawn.add(name)

    def draw(
        self, desired_m: FloatArray, paths: PathSet, contacts_m: FloatArray | None = None
    ) -> None:
        """``desired_m`` Shape (k, 3), ``contacts_m`` Shape (c, 3) [m], base frame."""
        self.contacts_m = np.zeros((0, 3)) if contacts_m is None else contacts_m
        behind = not paths.ending_selected  # another iteration picked: endings drawn thin
        ending_px = LEARNED_BEHIND_PX if behind else LEARNED_PX
        with self._server.atomic():
            spacing_m = DOT_SPACING_M / DOT_M * self.dot_m
            self._points("desired", dots(desired_m, spacing_m), RED, self.dot_m)
            self._lines("earlier", paths.earlier, GREY, THIN_PX)
            self._lines(
                "learned", [] if paths.learned is None else [paths.learned], BLACK, ending_px
            )
            self._lines("last", [] if paths.last is None else [paths.last], PURPLE, ending_px)
            self._lines(
                "current", [] if paths.current is None else [paths.current], BLUE, CURRENT_PX
            )
            self._points(
                "contacts",
                np.zeros((0, 3)) if contacts_m is None else contacts_m,
                ORANGE,
                CONTACT_M,
            )
