"""Test helpers shared across the suite (append-only)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
from numpy.typing import NDArray

from server.learning.demos import min_jerk


def assert_finite(*arrays: NDArray[np.float64]) -> None:
    for array in arrays:
        assert np.all(np.isfinite(array)), "non-finite values"


def simulate_reach(robot, gains, offset_m, *, duration_s: float = 1.0):
    """Execute a min-jerk reach from home by ``offset_m`` under eq. 7 with a zero TP, on the
    exact engine. Returns a dict: ``errors_m`` Shape (n,) tracking error norms, ``tau_nm``
    Shape (n, M) applied torques, ``qpos`` Shape (n, nq), ``p_d`` and ``p`` Shape (n, 3) [m].
    """
    from server.learning.demos import reach_dmp
    from server.learning.sim.factory import make_engine
    from server.learning.sim.plan import plans_for

    (plan,) = plans_for(robot, [reach_dmp(robot, np.asarray(offset_m, dtype=float), duration_s)])
    with make_engine(robot, gains=gains) as engine:
        (record,) = engine.execute([plan], [plan.zero_tp(robot.dof)])
    return {
        "errors_m": record.error_norm_m,
        "tau_nm": record.tau_total_nm,
        "qpos": record.qpos,
        "p_d": record.p_d_m,
        "p": record.p_m,
    }


# --- GPR generalization (tests/learning/test_generalize.py, test_active.py) ---------------


def synthetic_learned_cmp(
    c, *, n_dof: int = 3, n_dmp_basis: int = 30, n_joints: int = 4, n_tp_basis: int = 30
):
    """A learned CMP whose fields are smooth analytic functions of the query ``c``.

    c = (dx_m, dy_m[, duration_s, payload_kg]): the goal is y0 + (dx, dy, 0) [m]; DMP and TP
    weights vary like sines with ~2.5 rad per metre (smooth over the 0.2 m reach circle); the
    duration sets both tau; the payload adds a gravity-like torque 2.943 N m/kg per joint share.
    """
    from server.learning.cmp import Cmp
    from server.learning.dmp import Dmp
    from server.learning.tp import TorquePrimitive

    c = np.asarray(c, dtype=float)
    dx, dy = c[0], c[1]
    tau_s = float(c[2]) if c.size > 2 else 1.0
    payload_kg = float(c[3]) if c.size > 3 else 0.0
    i_dmp = np.arange(n_dmp_basis)[None, :]
    d = np.arange(n_dof)[:, None]
    w_dmp = 50 * np.sin(2.5 * dx + 0.2 * i_dmp + d) + 40 * np.cos(2.0 * dy - 0.1 * i_dmp)
    w_dmp = w_dmp * (1.0 + 0.3 * (tau_s - 1.0))
    i_tp = np.arange(n_tp_basis)[None, :]
    j = np.arange(n_joints)[:, None]
    w_tp = 3 * np.sin(3 * dx - 2 * dy + 0.25 * i_tp + j) / tau_s + 2.943 * payload_kg * (j + 1) / 4
    y0 = np.linspace(0.3, 0.5, n_dof)
    g = y0.copy()
    g[: min(2, n_dof)] += np.array([dx, dy])[: min(2, n_dof)]
    return Cmp(
        dmp=Dmp(w=w_dmp, y0=y0, g=g, tau_s=tau_s),
        tp=TorquePrimitive(w=w_tp, tau_s=tau_s),
        c=c,
    )


def iteration_trajectory(seed: int, *, n: int = 6, nq: int = 4, n_basis: int = 10, **extra):
    """A ``job_iterations.trajectory`` JSON as the job runner writes it (seeded values):
    ``db.iteration.IterationTrajectory.to_dict()`` of n samples, nq joints, a TP of
    n_basis bases whose weights all equal ``seed``."""
    rng = np.random.default_rng(seed)
    return {
        "times_s": np.linspace(0.0, 0.5, n).tolist(),
        "positions_m": rng.normal(size=(n, 3)).tolist(),
        "desired_m": rng.normal(size=(n, 3)).tolist(),
        "qpos": rng.normal(size=(n, nq)).tolist(),
        "tp_executed_w": np.full((nq, n_basis), float(seed)).tolist(),
        "tp_tau_s": 0.5,
        "tp_alpha_s": 2.0,
        "met": False,
        **extra,
    }


def circle_queries(n: int, radius_m: float = 0.2) -> NDArray[np.float64]:
    """``n`` goal offsets evenly on a circle, the layout of the reach protocol. Shape (n, 2)."""
    angles = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return radius_m * np.column_stack([np.cos(angles), np.sin(angles)])


def iiwa_or_skip():
    """The iiwa14 robot; skipped without MENAGERIE_ROOT outside CI (make test sets it)."""
    import os

    import pytest

    from server.learning.robots import load_robot

    if not os.environ.get("MENAGERIE_ROOT") and os.environ.get("CI") != "true":
        pytest.skip("MENAGERIE_ROOT unset (make test sets it to ../shared/menagerie)")
    return load_robot("iiwa14")


# --- CMP database and REST API (tests/db, tests/api) ---------------------------------------


def demonstration_body(
    *, n_samples: int = 120, duration_s: float = 1.0, offset_m=(0.1, 0.0, 0.0), start_m=None
) -> dict:
    """A min-jerk reach as the "demonstration" of POST /api/v1/cmps (base frame, metres).

    The default start is coman_arm's home end-effector position, rounded to 0.1 mm.
    """
    start = np.array([0.1596, -0.1387, -0.2062] if start_m is None else start_m, dtype=float)
    times = np.linspace(0.0, duration_s, n_samples)
    positions = min_jerk(times, duration_s, start, start + np.asarray(offset_m, dtype=float))
    return {"times": times.tolist(), "positions": positions.tolist()}


def cmp_create_body(*, robot: str = "coman_arm", name: str = "reach", query=(0.1, 0.0), **extra):
    """A valid POST /api/v1/cmps body; ``extra`` overrides or adds fields."""
    body = {
        "robot": robot,
        "name": name,
        "query": list(query),
        "query_space": "goal_offset",
        "demonstration": demonstration_body(),
        "n_basis": 20,
    }
    body.update(extra)
    return body


def table_snapshot(engine) -> dict[str, list[tuple]]:
    """Every row of every CMP-database table, ordered: compare before/after a request."""
    from sqlalchemy import select

    from db.base import Base

    snapshot = {}
    with engine.connect() as connection:
        for table in Base.metadata.sorted_tables:
            rows = connection.execute(select(table).order_by(*table.primary_key.columns))
            snapshot[table.name] = [tuple(row) for row in rows]
    return snapshot


#: Under pytest-xdist each worker hands out ports from its own block, below Linux's
#: ephemeral range (32768-60999), so two workers never race for one port and no outgoing
#: connection is given it meanwhile; one process alone lets the OS pick.
_PORT_BLOCK_START, _PORT_BLOCK_SIZE = 20000, 1000
_next_port: list[int] = []


def free_port() -> int:
    """A TCP port free right now on 127.0.0.1, never handed to another xdist worker."""
    import socket

    worker = os.environ.get("PYTEST_XDIST_WORKER", "")  # "gw0", "gw1", ...
    if not worker.startswith("gw"):
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            return int(sock.getsockname()[1])
    block = _PORT_BLOCK_START + int(worker[2:]) * _PORT_BLOCK_SIZE
    if not _next_port:
        _next_port.append(block)
    for _ in range(_PORT_BLOCK_SIZE):
        port = _next_port[0]
        _next_port[0] = block + (port + 1 - block) % _PORT_BLOCK_SIZE  # round the block
        with socket.socket() as sock:
            try:
                sock.bind(("127.0.0.1", port))
            except OSError:
                continue  # still held by an earlier test's server
            return port
    raise RuntimeError(f"no free port in {block}-{block + _PORT_BLOCK_SIZE - 1}")


def learn_into_provider(
    provider,
    job_id: str,
    *,
    robot_name="coman_arm",
    iterations=6,
    offset_m=(0.0, 0.14, 0.0),
    start_m=(0.0, 0.0, 0.0),
):
    """Run a real short learning job (one reach by ``offset_m`` from ``start_m`` away from
    home, exact engine, from the IK posture of its start) and feed every iteration to
    ``provider`` (an InMemoryProvider) as the jobs layer would.

    The default reach is sideways: coman_arm's forearm lies along +x, so a +x reach runs
    inside the forearm, hidden from a camera. Returns the LearningResult."""
    from server.learning.demos import min_jerk_demo
    from server.learning.dmp import Dmp
    from server.learning.learner import LearningConfig, learn
    from server.learning.robots import load_robot
    from server.learning.sim.factory import make_engine
    from server.learning.sim.plan import plans_for
    from web_viewer.provider import IterationFrame, JobSummary

    robot = load_robot(robot_name)
    start = robot.home_ee_position_m() + np.asarray(start_m, dtype=float)
    dmp = Dmp.fit(*min_jerk_demo(start, start + np.asarray(offset_m, dtype=float), 1.0))
    plans = plans_for(robot, [dmp], from_start=True)
    config = LearningConfig(max_iterations=iterations)
    provider.add(JobSummary(job_id, robot_name, "running", 0))

    def on_iteration(plan_index, iteration, log):
        final = log.converged or iteration == config.max_iterations - 1
        desired = plans[plan_index].p_d_m[::10]
        frame = IterationFrame.from_log(job_id, plan_index, log, desired, final=final)
        provider.add(JobSummary(job_id, robot_name, "running", iteration + 1), frame)

    with make_engine(robot) as engine:
        (result,) = learn(engine, plans, config=config, iter_callback=on_iteration)
    status = "succeeded" if result.converged else "failed"
    provider.add(JobSummary(job_id, robot_name, status, len(result.trace)))
    return result


def hardware_log(
    spec: dict, claim: str, p_d_m: NDArray[np.float64], error_m: float, w_end, **extra
) -> dict:
    """The body of ``POST /jobs/{id}/executions`` for an execution ``spec`` (the reply of
    ``executions/next``): the robot at ``p_d_m`` Shape (L, 3) + ``error_m`` along x at every
    step, e_p of eq. 14 from those, ``w_end`` as the TP at its end; ``extra`` adds fields."""
    L = spec["n_steps"]
    p = p_d_m + np.array([error_m, 0.0, 0.0])
    return {
        "claim": claim,
        "sequence": spec["sequence"],
        "times_s": (np.arange(L) * spec["dt_s"]).tolist(),
        "p_m": p.tolist(),
        "p_d_m": p_d_m.tolist(),
        "e_p": float(np.linalg.norm(p_d_m - p, axis=1).sum()),
        "w_end": w_end,
        **extra,
    }


def cheap_key_hasher():
    """argon2 with its cheapest parameters (1 pass, 1 MiB: a verify well under 1 ms, against
    ~0.14 s), for tests that make and check many keys; tests/api/test_auth.py checks the
    real parameters. Patch it in as ``server.access._HASHER``."""
    from pwdlib import PasswordHash
    from pwdlib.hashers.argon2 import Argon2Hasher

    return PasswordHash((Argon2Hasher(time_cost=1, memory_cost=1024),))


@contextmanager
def serving_in_thread(app) -> Iterator[str]:
    """``app`` on uvicorn in a thread on a free loopback port; yields its root URL."""
    import threading
    import time

    import uvicorn

    port = free_port()
    config = uvicorn.Config(
        app, host="127.0.0.1", port=port, log_level="warning", timeout_graceful_shutdown=5
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=20)


def keyed_database(url: str, roles) -> dict:
    """Upgrade the database at ``url`` and make one key per role, named ``the-<role>``;
    returns {role: key}. Use with :func:`cheap_key_hasher` patched in."""
    from db.engine import Database
    from db.migrate import upgrade
    from server.access import create_key

    database = Database.connect(url)
    try:
        upgrade(database.engine)
        with database.transaction() as session:
            return {
                role: create_key(session, name=f"the-{role.value}", role=role, actor="test")[0]
                for role in roles
            }
    finally:
        database.close()


def hand_written_loop(robot, plan, gains_eq13, w0: np.ndarray, *, lam, p0, q_rest=None):
    """Eq. 7 and eq. 10-13 written out here, independently of the engine: plain MjData,
    mj_jacSite, the per-sample RecursiveRegression.update, from rest at the plan's start
    posture (home when it has none); the posture spring of eq. 7 pulls toward ``q_rest``
    (default: that start posture). Returns (positions, weights, postures)."""
    import mujoco

    from server.learning.rls import RecursiveRegression
    from server.learning.sim.factory import make_engine

    engine = make_engine(robot)
    model, law = engine.plant.model, engine.plant.law
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    q0 = robot.home_qpos if plan.q0_rad is None else plan.q0_rad
    data.qpos[:] = q0
    mujoco.mj_forward(model, data)
    q_rest = q0 if q_rest is None else q_rest
    site = engine.plant.ee_site_id
    regression = RecursiveRegression(w0, P0=p0, lam=lam)
    jac = np.zeros((3, model.nv))
    positions = np.empty((plan.n_steps, 3))
    postures = np.empty((plan.n_steps, model.nq))
    for k in range(plan.n_steps):
        mujoco.mj_kinematics(model, data)  # mj_step left the kinematics of step k - 1
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacSite(model, data, jac, None, site)
        p = data.site_xpos[site].copy()
        e = plan.p_d_m[k] - p
        e_dot = plan.p_dot_d_m_s[k] - jac @ data.qvel
        tau_f = plan.psi_normalized[k] @ regression.w.T  # eq. 8 with w(k)
        q, q_dot = data.qpos[None], data.qvel[None]
        tau = law.torque(jac[None], e[None], e_dot[None], q, q_dot, tau_f[None], q_rest_rad=q_rest)
        eps = jac.T @ (gains_eq13.alpha_t * e + gains_eq13.beta_t * e_dot)  # eq. 13
        positions[k], postures[k] = p, data.qpos
        data.ctrl[:] = tau
        mujoco.mj_step(model, data)
        regression.update(plan.psi[k], eps)  # eq. 10-11 after step k: w(k+1)
    return positions, regression.w, postures


def build_failure(native: Any) -> str | None:
    """Why ``native.build()`` fails here (no compiler, a failed build), or None where it
    builds: ``native`` is either compiled core's module (server.learning.native or
    cmpdb.runtime.native)."""
    try:
        native.build()
    except native.NativeUnavailableError as exc:
        return str(exc)
    return None
