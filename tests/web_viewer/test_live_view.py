"""LiveView driven by a provider fed from a real learning run (no browser: see tests/e2e)."""

from __future__ import annotations

import httpx
import mujoco
import numpy as np
import pytest

from server.learning.robots import load_robot
from server.settings import Settings
from tests.utils import free_port, learn_into_provider
from web_viewer import InMemoryProvider, LiveView
from web_viewer.app import HOLD_S, Playback
from web_viewer.robot_view import RobotView


@pytest.fixture(scope="module")
def learned():
    provider = InMemoryProvider()
    result = learn_into_provider(provider, "job-1", iterations=8)
    return provider, result


@pytest.fixture
def view(learned):
    provider, _ = learned
    live = LiveView(provider, port=free_port())  # threads not started: poll_once by hand
    yield live
    live.server.stop()


def test_poll_draws_the_newest_iteration_and_its_charts(view, learned):
    _, result = learned
    view.poll_once()
    last = result.trace[-1]
    assert view.controls.job.value == "job-1"
    assert view.controls.iteration.value == last.index  # following live
    # Deterministic: this run meets e_c = 1.0 (1 mm mean) in its 2nd (learning) execution,
    # e_p = 3.57, 0.67, and the 3rd, its TP fixed, confirms it (0.44), so the job ends
    # "succeeded" after 3 executions.
    assert result.converged and len(result.trace) == 3
    assert (
        view.controls.status.content
        == "**job-1** · robot `coman_arm` · **succeeded** · 3 iteration(s) done"
    )
    x, e_p = view.error_plot.handle.data
    assert np.array_equal(x, [log.index for log in result.trace])
    assert np.allclose(e_p, [log.e_p for log in result.trace], rtol=1e-12)
    assert view.torque_plot.handle is not None
    assert len(view.torque_plot.handle.data) == 1 + 4  # t and coman_arm's 4 joints
    assert view.paths is not None
    assert view.paths.drawn == {"desired", "earlier", "learned"}  # newest is the learned one
    assert view.playback is not None
    assert np.array_equal(view.playback.qpos, last.qpos)
    redraws = view.redraws
    view.poll_once()
    assert view.redraws == redraws  # nothing new: nothing redrawn


def test_picking_an_iteration_stops_following_and_draws_it_blue(view, learned):
    _, result = learned
    view.poll_once()
    view._pick_iteration(1)  # what the slider's callback does for a user's change
    view.poll_once()
    assert view.controls.follow.value is False
    assert view.controls.iteration.value == 1
    assert view.paths is not None and "current" in view.paths.drawn
    assert view.playback is not None
    assert np.array_equal(view.playback.qpos, result.trace[1].qpos)
    view._set_follow(True)
    view.poll_once()
    assert view.controls.iteration.value == result.trace[-1].index


def test_a_job_that_starts_away_from_home_is_shown_from_its_start_posture():
    """The view replays each execution's recorded postures: a movement that starts 5 cm
    from home is drawn from its IK start posture at t = 0, not from home."""
    provider = InMemoryProvider()
    result = learn_into_provider(provider, "away", iterations=3, start_m=(0.0, -0.05, 0.0))
    live = LiveView(provider, port=free_port())
    try:
        live.poll_once()
        playback = live.playback
        assert playback is not None
        robot = load_robot("coman_arm")
        first = playback.pose_at(playback.started)
        np.testing.assert_array_equal(first, result.trace[-1].qpos[0])
        start = robot.home_ee_position_m() + np.array([0.0, -0.05, 0.0])
        assert np.linalg.norm(robot.ee_position_m(first) - start) < 2e-4  # m: y0 of the fit
        assert np.abs(first - robot.home_qpos).max() > 0.1  # rad: not home
    finally:
        live.server.stop()


def test_robot_view_poses_bodies_as_mujoco_kinematics():
    robot = load_robot("coman_arm")
    model = robot.model
    rng = np.random.default_rng(7)
    view = LiveView(InMemoryProvider(), port=free_port())
    try:
        robot_view = RobotView(view.server, model, name="check")
        q = robot.home_qpos + rng.uniform(-0.5, 0.5, model.nq)
        robot_view.show(q)
        data = mujoco.MjData(model)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for body, position in robot_view.body_positions_m().items():
            assert np.linalg.norm(position - data.xpos[body]) < 1e-9  # float64 round trip
    finally:
        view.server.stop()


def test_playback_replays_at_real_time_and_loops():
    times = np.linspace(0.0, 1.0, 201)  # 5 ms samples, as the learner's decimation
    qpos = np.arange(201, dtype=float)[:, None]
    playback = Playback(robot=None, times_s=times, qpos=qpos, started=100.0)  # type: ignore[arg-type]
    assert playback.pose_at(100.0)[0] == 0.0
    assert playback.pose_at(100.5012)[0] == 100.0  # t = 0.5 s -> sample 100
    assert playback.pose_at(101.0 + HOLD_S / 2)[0] == 200.0  # holds the end pose
    assert playback.pose_at(101.0 + HOLD_S + 0.25)[0] == 50.0  # looped: t = 0.25 s


def test_viewer_process_is_off_with_port_zero_and_serves_otherwise(tmp_path):
    from server.api.viewer_process import start_viewer_process

    url = f"sqlite:///{tmp_path / 'viewer.sqlite3'}"
    assert start_viewer_process(Settings(database_url=url, viewer_port=0)) is None
    port = free_port()
    # an API on every interface still keeps viser (no key check) on loopback
    view = start_viewer_process(Settings(database_url=url, host="0.0.0.0", viewer_port=port))
    assert view is not None
    try:
        assert view.url == f"http://localhost:{port}"
        assert httpx.get(view.url, timeout=10.0).status_code == 200  # viser's page
        assert listening_addresses(port) == {"127.0.0.1"}
    finally:
        view.stop()


def listening_addresses(port: int) -> set[str]:
    """IPv4 and IPv6 addresses listening on TCP ``port``, from Linux's /proc/net/tcp*."""
    import ipaddress
    from pathlib import Path

    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not Path(table).exists():
            pytest.skip(f"{table} missing: not Linux")
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                raw = bytes.fromhex(address)
                # the kernel prints each 32-bit word in host (little-endian) order
                words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
                found.add(str(ipaddress.ip_address(words)))
    return found


def test_an_unchanged_pose_and_unchanged_paths_are_not_sent_again(view, monkeypatch):
    """The live view's cost to an in-process learner is its threads' wake-ups (bench viewer):
    a replay's hold (the same pose every tick) opens no atomic block, hence no wake-up of
    viser's event loop, and a redraw re-sends only the path nodes that changed."""
    view.poll_once()
    playback = view.playback
    assert playback is not None and view.paths is not None
    blocks = []
    real_atomic = view.server.atomic

    def counting_atomic():
        blocks.append(1)
        return real_atomic()

    monkeypatch.setattr(view.server, "atomic", counting_atomic)
    playback.robot.show(playback.qpos[-1])
    playback.robot.show(playback.qpos[-1])  # held: the same pose again
    assert len(blocks) == 1
    playback.robot.show(playback.qpos[0])
    assert len(blocks) == 2
    sent = []
    real_add = view.server.scene.add_point_cloud
    monkeypatch.setattr(
        view.server.scene,
        "add_point_cloud",
        lambda name, *a, **k: sent.append(name) or real_add(name, *a, **k),
    )
    view._request()  # a redraw with nothing new: the desired dots stay as sent
    view.poll_once()
    assert view.redraws >= 2 and sent == []
    assert view.paths.drawn == {"desired", "earlier", "learned"}


class _DownProvider:
    """A provider whose database is down until ``up`` is set."""

    def __init__(self) -> None:
        self.up = False
        self.reads = 0

    def jobs(self):
        self.reads += 1
        if not self.up:
            raise ConnectionRefusedError("connection to 127.0.0.1:5432 refused")
        return []

    def frames(self, job_id, after=-1):
        return []


def test_a_database_that_is_down_is_logged_once_not_per_poll(caplog):
    """Down for a minute, the view logged 189 tracebacks (24,393 lines), 3 a second."""
    import logging
    import time

    caplog.set_level(logging.INFO, logger="web_viewer.app")
    provider = _DownProvider()
    live = LiveView(provider, port=free_port(), poll_hz=50.0).start()
    try:
        deadline = time.monotonic() + 10.0
        while provider.reads < 20 and time.monotonic() < deadline:
            time.sleep(0.02)
        provider.up = True
        start = provider.reads
        while provider.reads < start + 3 and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        live.stop()
        live.server.stop()
    assert provider.reads >= 20
    lines = [r for r in caplog.records if r.name == "web_viewer.app"]
    failed = [r for r in lines if "poll failed" in r.getMessage()]
    assert len(failed) == 1 and failed[0].exc_info is not None  # one traceback
    assert any("work again" in r.getMessage() for r in lines)
