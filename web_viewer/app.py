"""LiveView: a viser server that polls a :class:`ViewerProvider` and draws what it finds.

Two daemon threads: the poller (``poll_hz``) reads new frames and redraws paths and charts
only when something changed; the animator (``pose_hz``) replays the selected iteration's
decimated qpos at real time, looping. Neither runs learning code: this is an adapter.

Which job it shows: until a user picks one (or stops following live), the newest running
job, else the one shown, else the newest; ticking "Follow live" again lets it follow again.
The camera is aimed at the robot, its scene and the desired paths of all the job's movements
seen whenever the job shown changes, and again when a later movement's path leaves the box
aimed at (:class:`~web_viewer.camera.CameraDirector`: a camera its user moved stays put).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser

from server.learning.robots import Robot, load_robot
from server.learning.validation import FloatArray
from web_viewer.camera import CameraDirector, robot_points_world, scene_points
from web_viewer.frames import JobFrames, followed_job, paths_to_draw
from web_viewer.gui import Controls, job_line
from web_viewer.paths import PathLayer
from web_viewer.plots import ContactPlot, ErrorPlot, TorquePlot
from web_viewer.provider import JobSummary, ViewerProvider
from web_viewer.robot_view import RobotView

log = logging.getLogger(__name__)
#: Pause at the end of a replay before it loops [s].
HOLD_S = 0.5
#: The arm often lies along its own path (a reach along the forearm): ghost it.
ROBOT_OPACITY = 0.55


@dataclass(frozen=True)
class Playback:
    robot: RobotView
    times_s: FloatArray  # from 0 at the execution's start
    qpos: FloatArray
    started: float  # time.monotonic() at t = 0

    def pose_at(self, now: float) -> FloatArray:
        elapsed = (now - self.started) % (float(self.times_s[-1]) + HOLD_S)
        i = int(np.searchsorted(self.times_s, elapsed, side="right")) - 1
        return self.qpos[min(max(i, 0), len(self.qpos) - 1)]


class LiveView:
    def __init__(
        self,
        provider: ViewerProvider,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        poll_hz: float = 5.0,
        pose_hz: float = 40.0,
        robot_loader: Callable[[str], Robot] | None = None,
    ) -> None:
        self.provider = provider
        self.poll_hz, self.pose_hz = poll_hz, pose_hz
        # The provider's robots when it has its own (a database's registered ones too)
        own: Callable[[str], Robot] = getattr(provider, "load_robot", load_robot)
        self._robot_loader = robot_loader or own
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.scene.set_up_direction("+z")  # MuJoCo's world is z-up
        self.host = host
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._job_id: str | None = None
        self._job_pinned = False  # a user chose the job: stop following the newest
        self._known: set[str] | None = None  # jobs listed when the view last followed live
        self._plan = 0
        self._iteration: int | None = None
        self._follow = True
        self._dirty = False
        self._cache: dict[str, JobFrames] = {}
        self._loaded: dict[str, Robot] = {}
        self._robot_points: dict[str, FloatArray] = {}  # robot -> its robot_points_world
        self.robots: dict[str, RobotView] = {}
        self.paths: PathLayer | None = None
        self._paths_robot: str | None = None
        self._aimed: tuple[str, str] | None = None  # (job id, robot) the camera is aimed at
        self._aimed_plans: set[int] = set()  # the movements of that job seen when aiming
        self._aim_direction = np.zeros(3)  # the view direction that job was first aimed from
        self.playback: Playback | None = None
        self.pose_updates = 0
        self.redraws = 0
        self.controls = Controls(
            self.server,
            on_job=self._pick_job,
            on_plan=self._pick_plan,
            on_iteration=self._pick_iteration,
            on_follow=self._set_follow,
            on_replay=self.replay,
        )
        self.camera = CameraDirector(self.server)
        self.error_plot = ErrorPlot(self.server)
        self.torque_plot = TorquePlot(self.server)
        self.contact_plot = ContactPlot(self.server)

    # -- lifecycle ------------------------------------------------------------------------
    def get_port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = "localhost" if self.host in ("0.0.0.0", "127.0.0.1") else self.host
        return f"http://{host}:{self.get_port()}"

    def start(self) -> LiveView:
        for target, name in ((self._poll_loop, "viewer-poll"), (self._animate_loop, "viewer-pose")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self.server.stop()

    def __enter__(self) -> LiveView:
        return self.start()

    def __exit__(self, *_: object) -> None:
        self.stop()

    # -- user input (viser's callback threads): set state, wake the poller ---------------
    def _request(self, **changes: object) -> None:
        with self._lock:
            for name, value in changes.items():
                setattr(self, f"_{name}", value)
            self._dirty = True
        self._wake.set()

    def _pick_job(self, job_id: str) -> None:
        self._request(job_id=job_id, job_pinned=True, plan=0, iteration=None)

    def _pick_plan(self, plan: int) -> None:
        self._request(plan=plan, iteration=None)

    def _pick_iteration(self, iteration: int) -> None:
        self._request(iteration=iteration, follow=False, job_pinned=True)
        self.controls.show_follow(False)

    def _set_follow(self, follow: bool) -> None:
        self._request(follow=follow, job_pinned=not follow)

    def replay(self) -> None:
        playback = self.playback
        if playback is not None:
            self.playback = Playback(
                playback.robot, playback.times_s, playback.qpos, time.monotonic()
            )

    # -- poller ---------------------------------------------------------------------------
    def _poll_loop(self) -> None:
        failing: str | None = None  # the error of the polls failing now, logged once
        while not self._stop.is_set():
            self._wake.wait(1.0 / self.poll_hz)
            self._wake.clear()
            try:
                self.poll_once()
            except Exception as exc:  # a bad provider read must not kill the live view
                # A database that is down fails every poll (5 a second): one traceback when
                # it starts, one line when it changes, one when it recovers.
                text = f"{type(exc).__name__}: {exc}"
                if failing is None:
                    log.exception("live view: poll failed (retrying quietly)")
                elif text != failing:
                    log.error("live view: poll still failing: %s", text)
                failing = text
            else:
                if failing is not None:
                    log.info("live view: polls work again")
                failing = None

    def poll_once(self) -> None:
        """Read the provider once and redraw if anything changed (the poller's body)."""
        jobs = self.provider.jobs()
        with self._lock:
            if self._job_pinned:
                followed = self._job_id
            else:
                followed = followed_job(jobs, self._job_id, self._known)
                self._known = {job.id for job in jobs}
            if followed != self._job_id:
                self._job_id, self._plan, self._iteration = followed, 0, None
                self._dirty = True
            job_id = self._job_id
        summary = next((job for job in jobs if job.id == job_id), None)
        redraw = False
        if summary is not None:
            cache = self._cache.setdefault(summary.id, JobFrames())
            # One iteration back: another movement's frame of the last iteration may be late.
            added = cache.merge(self.provider.frames(summary.id, after=cache.last_iteration - 1))
            # a job that finished adds no frame but now shows its last path
            status_changed, cache.status = cache.status != summary.status, summary.status
            with self._lock:
                redraw, self._dirty = added or status_changed or self._dirty, False
        # One message window per poll, not one per control, chart and path: each window
        # wakes viser's event loop and every client, which in-process learning pays for.
        with self.server.atomic():
            self.controls.show_jobs(jobs, job_id)
            line = job_line(summary)
            if self.controls.status.content != line:
                self.controls.status.content = line
            if summary is not None and redraw:
                self._redraw(summary, cache)

    def _load(self, name: str) -> Robot:
        if name not in self._loaded:
            self._loaded[name] = self._robot_loader(name)
        return self._loaded[name]

    def _robot(self, name: str) -> RobotView:
        if name not in self.robots:
            robot = self._load(name)
            self.robots[name] = RobotView(
                self.server, robot.model, name=name, opacity=ROBOT_OPACITY
            )
        return self.robots[name]

    def _redraw(self, summary: JobSummary, cache: JobFrames) -> None:
        robot_view = self._robot(summary.robot)
        for name, view in self.robots.items():
            if view.visible != (name == summary.robot):
                view.visible = name == summary.robot
        if self.paths is None or self._paths_robot != summary.robot:
            self.paths = PathLayer(self.server, *self._load(summary.robot).base_pose)
            self._paths_robot = summary.robot
        with self._lock:
            plans = sorted(cache.by_plan) or [0]
            plan = self._plan if self._plan in cache.by_plan else plans[0]
            frames = cache.plan(plan)
            if not frames:
                return
            iterations = [f.iteration for f in frames]
            wanted = self._iteration
            if self._follow or wanted is None:
                wanted = iterations[-1]
            # the nearest iteration at or below the wanted one (the slider may overshoot)
            frame = next((f for f in reversed(frames) if f.iteration <= wanted), frames[0])
            self._plan, self._iteration = plan, frame.iteration
        self.controls.show_selection(plans, plan, iterations)
        self.controls.show_iteration(frame.iteration)
        self._aim(summary, cache, plan)
        paths = paths_to_draw(frames, frame, finished=summary.finished)
        self.paths.draw(frame.desired_m, paths, frame.impact_points_m)
        self.error_plot.update(frames)
        self.torque_plot.update(frame)
        self.contact_plot.update(frame)
        if frame.qpos.shape[1] != robot_view.model.nq:  # a provider bug: say so once, draw on
            log.error("live view: job %s sends qpos of %s joints", summary.id, frame.qpos.shape)
            self.playback = None
        else:
            times = frame.times_s - frame.times_s[0]
            self.playback = Playback(robot_view, times, frame.qpos, time.monotonic())
        self.redraws += 1

    def _aim(self, summary: JobSummary, cache: JobFrames, plan: int) -> None:
        """Aim the camera at the robot and every movement's desired path seen of a job new to
        the view (the view direction from the shown movement's path); for a movement that
        appears later, whose path leaves the box aimed at, again from that direction (a
        camera its user moved stays put, :class:`~web_viewer.camera.CameraDirector`)."""
        assert self.paths is not None
        # each movement's desired path, the shown one first (it sets the view direction)
        order = sorted(cache.by_plan, key=lambda p: (p != plan, p))
        desired = {p: cache.plan(p)[-1].desired_m for p in order}
        robot = self._load(summary.robot)
        new_job = self._aimed is None or self._aimed[0] != summary.id
        if not new_job:
            added = [p for p in desired if p not in self._aimed_plans]
            if not added:
                return
            self._aimed_plans |= set(added)
            if self.camera.covers(np.concatenate([robot.base_to_world(desired[p]) for p in added])):
                return
        if summary.robot not in self._robot_points:  # geom boxes: once per robot
            self._robot_points[summary.robot] = robot_points_world(robot)
        points, direction = scene_points(
            robot, list(desired.values()), self._robot_points[summary.robot]
        )
        if new_job:
            self._aim_direction = direction
            self._aimed_plans = set(desired)
        changed = self._aimed is None or self._aimed[1] != summary.robot
        pose = self.camera.aim(points, self._aim_direction, force=new_job and changed)
        self.paths.size_dots(pose.metres_per_px())
        self._aimed = (summary.id, summary.robot)

    # -- animator -------------------------------------------------------------------------
    def _animate_loop(self) -> None:
        period = 1.0 / self.pose_hz
        deadline = time.monotonic()
        while not self._stop.is_set():
            playback = self.playback
            if playback is not None:
                try:
                    playback.robot.show(playback.pose_at(time.monotonic()))
                    self.pose_updates += 1
                except Exception:
                    log.exception("live view: pose update failed")
            deadline += period
            delay = deadline - time.monotonic()
            if delay < -period:  # fell behind (GIL held elsewhere): do not burst to catch up
                deadline, delay = time.monotonic(), 0.0
            self._stop.wait(max(delay, 0.0))
