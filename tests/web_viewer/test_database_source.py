"""The viewer's DB-backed provider (web_viewer/database.py) and which job it follows."""

from __future__ import annotations

import numpy as np
import pytest

from db.engine import Database
from db.migrate import upgrade
from db.repository.jobs import add_iteration, create_job
from tests.utils import free_port, iteration_trajectory
from web_viewer import InMemoryProvider, JobSummary, LiveView
from web_viewer.database import DatabaseViewerProvider
from web_viewer.frames import followed_job

N, NQ, N_BASIS = 6, 4, 10
METRICS = {"max_error_m": 0.0, "final_error_m": 0.0, "peak_torque_nm": 0.0}


def trajectory(seed: int, *, met: bool = False) -> dict:
    return iteration_trajectory(seed, n=N, nq=NQ, n_basis=N_BASIS, met=met)


@pytest.fixture
def database(tmp_path):
    database = Database.connect(f"sqlite:///{tmp_path / 'viewer.sqlite3'}")
    upgrade(database.engine)
    yield database
    database.close()


def add(session, job_id: int, iteration: int, traj: dict | None, e_p: float = 1.0) -> None:
    add_iteration(
        session,
        job_id=job_id,
        iteration=iteration,
        query_index=0,
        query_iteration=iteration,
        metrics={"e_p": e_p, "mean_error_m": e_p / N, **METRICS},
        tp_w=np.full((NQ, N_BASIS), 100.0 + iteration).tolist(),  # the *next* TP
        trajectory=traj,
    )


def test_frames_come_from_rows_in_order_and_bad_rows_are_skipped(database):
    with database.transaction() as session:
        first = create_job(session, type="learn", params={"cmp_id": 1, "robot": "coman_arm"})
        second = create_job(session, type="learn", params={"cmp_id": 2, "robot": "coman_arm"})
        add(session, first.id, 0, trajectory(0), e_p=3.0)
        bad = trajectory(1)
        bad["positions_m"] = bad["positions_m"][:-1]  # one sample short of times_s
        add(session, first.id, 1, bad)
        add(session, first.id, 2, None)  # no trajectory: nothing to draw
        add(session, first.id, 3, trajectory(3, met=True), e_p=0.5)
        first_id, second_id = first.id, second.id
    provider = DatabaseViewerProvider(database)

    jobs = provider.jobs()
    assert [job.id for job in jobs] == [str(first_id), str(second_id)]  # oldest first
    assert [job.iterations_done for job in jobs] == [4, 0]  # rows, drawable or not
    assert jobs[0].robot == "coman_arm" and jobs[0].status == "queued"

    frames = provider.frames(str(first_id))
    assert [f.iteration for f in frames] == [0, 3]  # the short row and the empty one skipped
    assert [f.final for f in frames] == [False, True]  # "met" marks the learned execution
    assert frames[0].e_p == 3.0
    # the TP the execution ran with, not the updated one the row's tp_w holds
    assert np.all(frames[1].tp_w == 3.0)
    assert frames[1].path_m.shape == (N, 3) and frames[1].qpos.shape == (N, NQ)
    assert [f.iteration for f in provider.frames(str(first_id), after=0)] == [3]
    assert provider.frames(str(second_id)) == []


def summary(job_id: str, status: str) -> JobSummary:
    return JobSummary(job_id, "coman_arm", status, 0)


def test_followed_job_prefers_the_newest_running_one():
    jobs = [summary("a", "succeeded"), summary("b", "running"), summary("c", "queued")]
    assert followed_job(jobs, None) == "b"
    assert followed_job([*jobs, summary("d", "running")], "b") == "d"
    finished = [summary("a", "succeeded"), summary("b", "failed")]
    assert followed_job(finished, "a") == "a"  # nothing running: stay on the one shown
    assert followed_job(finished, "gone") == "b"  # the one shown is not listed: the newest
    assert followed_job([], None) is None
    # a job that ran to its end between two looks is still new: it takes the view
    assert followed_job([*finished, summary("c", "failed")], "a", known={"a", "b"}) == "c"
    assert followed_job(finished, "a", known={"a", "b"}) == "a"


def test_view_follows_new_jobs_until_a_user_picks_one():
    provider = InMemoryProvider()
    view = LiveView(provider, port=free_port())  # threads not started: poll_once by hand
    try:
        provider.add(summary("a", "running"))
        view.poll_once()
        assert view.controls.job.value == "a"
        provider.add(summary("a", "succeeded"))
        provider.add(summary("b", "running"))
        view.poll_once()
        assert view.controls.job.value == "b"  # nobody chose: the newest running job
        view._pick_job("a")  # what the dropdown's callback does for a user's change
        provider.add(summary("c", "running"))
        view.poll_once()
        assert view.controls.job.value == "a"  # the user's choice stays
        view._set_follow(True)  # the user ticks "Follow live" again
        view.poll_once()
        assert view.controls.job.value == "c"
    finally:
        view.server.stop()


def test_contact_force_and_points_come_from_the_trajectory_when_written(database):
    """The optional keys the job layer writes for a scene: ``contact_force_n`` (one |F| [N]
    per ``times_s`` sample) and ``contact_points_m`` (c x 3, base frame [m])."""
    force = [0.0, 0.0, 5.0, 9.0, 0.0, 0.0]
    with database.transaction() as session:
        record = create_job(session, type="learn", params={"cmp_id": 1, "robot": "coman_arm"})
        add(session, record.id, 0, {**trajectory(0), "contact_force_n": force})
        points = {"contact_force_n": force, "contact_points_m": [[0.1, 0.2, 0.3]]}
        add(session, record.id, 1, {**trajectory(1), **points})
        add(session, record.id, 2, {**trajectory(2), "contact_force_n": force[:-1]})  # short
        add(session, record.id, 3, trajectory(3))  # a bare arm: neither key
        job_id = str(record.id)
    frames = DatabaseViewerProvider(database).frames(job_id)
    assert [f.iteration for f in frames] == [0, 1, 3]  # the short force list skipped
    assert np.array_equal(frames[0].contact_force_n, force)
    assert np.array_equal(frames[0].impact_points_m, frames[0].path_m[[2]])  # onset at 2
    assert np.array_equal(frames[1].impact_points_m, [[0.1, 0.2, 0.3]])
    assert frames[2].contact_force_n is None and frames[2].impact_points_m.shape == (0, 3)
