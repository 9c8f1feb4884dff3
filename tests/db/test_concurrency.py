"""Two processes writing CMPs into one SQLite file at the same time lose nothing."""

from __future__ import annotations

import multiprocessing

import numpy as np
from sqlalchemy import select

from db.engine import Database
from db.migrate import upgrade
from db.models import CmpRecord, Provenance
from db.repository.robots import ensure_robot

N_PER_PROCESS = 25


def _writer(url: str, worker: int, barrier) -> None:
    from db.repository.cmps import create_cmp
    from server.learning.cmp import Cmp
    from server.learning.dmp import Dmp

    database = Database.connect(url)
    dmp = Dmp(w=np.zeros((3, 5)), y0=np.zeros(3), g=np.ones(3), tau_s=1.0)
    barrier.wait()
    for k in range(N_PER_PROCESS):
        # One transaction per CMP that reads (robot row, query-space dimension) before it
        # writes: under a deferred BEGIN the other process's commit makes the upgrade to a
        # write fail at once ("database is locked", no busy wait).
        with database.transaction() as session:
            create_cmp(
                session,
                robot="arm",
                name=f"w{worker}-{k}",
                cmp=Cmp(dmp=dmp, tp=None, c=np.array([worker, k], dtype=float)),
                query_space="goal_offset",
                provenance=Provenance.ZERO,
            )
    database.close()


def test_two_processes_lose_no_cmp(fresh_db_url) -> None:
    url = fresh_db_url("sqlite")
    database = Database.connect(url)
    upgrade(database.engine)
    with database.transaction() as session:
        ensure_robot(session, name="arm", dof=2, joint_names=["a", "b"])
    context = multiprocessing.get_context("fork")
    barrier = context.Barrier(2)
    workers = [context.Process(target=_writer, args=(url, w, barrier)) for w in range(2)]
    for process in workers:
        process.start()
    for process in workers:
        process.join(timeout=60)
    assert [process.exitcode for process in workers] == [0, 0]
    with database.read() as session:
        names = session.scalars(select(CmpRecord.name)).all()
    database.close()
    expected = {f"w{w}-{k}" for w in range(2) for k in range(N_PER_PROCESS)}
    assert len(names) == 2 * N_PER_PROCESS and set(names) == expected
