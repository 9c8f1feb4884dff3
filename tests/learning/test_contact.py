"""Contact force from mj_contactForce, the scenes, and the engine's per-step contact record."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from server.experiments.hammer import pre_contact_steps, strike_demo, strike_dmp, table_top_z_m
from server.learning.demos import reach_dmp
from server.learning.robots import load_robot
from server.learning.robots.hammer import HAMMER_16OZ, STEEL_DENSITY_KG_M3
from server.learning.robots.scenes import OBSTACLE_CONTACT_AFTER_M, TABLE_BELOW_FACE_M
from server.learning.sim.contact import ContactSide
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import ExecutionPlan, plans_for
from server.learning.sim.record import ExecutionRecord
from tests.utils import iiwa_or_skip

G = 9.81
RESTING = """
<mujoco>
  <option timestep="0.001" gravity="0 0 -{g}"/>
  <worldbody>
    <body name="table" pos="0 0 -0.02"><geom type="box" size="0.3 0.3 0.02"/></body>
    <body name="load" pos="0.05 -0.02 0.04">
      <freejoint/>
      <geom type="box" size="0.04 0.03 0.04" mass="{m}"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.mark.parametrize("mass_kg", [0.5, 2.0, 7.3])
def test_a_resting_body_feels_its_weight(mass_kg: float) -> None:
    """A box at rest on the table: the net contact force on it (4 corner contacts) is m g up."""
    model = mujoco.MjModel.from_xml_string(RESTING.format(g=G, m=mass_kg))
    data = mujoco.MjData(model)
    for _ in range(2000):  # 2 s: settled
        mujoco.mj_step(model, data)
    force = ContactSide(model, ("table",)).net_force_world_n(model, data)
    assert data.ncon >= 4
    assert abs(force[2] - mass_kg * G) < 1e-6 * mass_kg * G  # at rest: exactly its weight
    assert np.linalg.norm(force[:2]) < 1e-6  # no tangential force on a level table


def test_the_environment_alone_counts_no_force() -> None:
    model = mujoco.MjModel.from_xml_string(RESTING.format(g=G, m=1.0))
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data)
    assert ContactSide(model, ()).any is False
    assert ContactSide(model, ()).force_norm_n(model, data) == 0.0


def test_a_bare_arm_records_zero_contact_force() -> None:
    coman = load_robot("coman_arm")
    (plan,) = plans_for(coman, [reach_dmp(coman, np.array([0.14, 0.0, 0.0]))])
    with make_engine(coman) as engine:
        (record,) = engine.execute([plan], [plan.zero_tp(coman.dof)])
    assert record.contact_force_n.shape == (plan.n_steps,)
    assert not record.contact_force_n.any()
    assert record.peak_contact_force_n == 0.0 and record.contact_impulse_ns == 0.0
    built = ExecutionRecord(
        record.times_s, record.p_d_m, record.p_m, record.qpos, record.tau_total_nm, record.w_end
    )
    assert built.contact_force_n.shape == (plan.n_steps,) and not built.contact_force_n.any()


@pytest.fixture(scope="module")
def hammer_scene():
    return load_robot("coman_arm_hammer")


@pytest.fixture(scope="module")
def strike(hammer_scene):
    return ExecutionPlan(strike_dmp(hammer_scene), hammer_scene.timestep_s)


def test_both_backends_measure_the_same_strike(hammer_scene, strike) -> None:
    """The batch path (step, read the contacts, then the stages) against plain mj_step, for
    two simulations side by side (a zero TP and a constant 1 N m one)."""
    zero = strike.zero_tp(hammer_scene.dof)
    tps = [zero, zero.with_weights(np.ones_like(zero.w))]
    records = {}
    for engine in ("exact", "reference"):
        with make_engine(hammer_scene, engine) as sim:
            records[engine] = sim.execute([strike, strike], tps)
    for batch, loop in zip(records["exact"], records["reference"], strict=True):
        assert np.abs(batch.p_m - loop.p_m).max() < 1e-12  # m: the same trajectory
        # N: 1e-9 of the ~1 kN peak (measured 8e-9 N: the 2 ms contact amplifies rounding)
        assert np.abs(batch.contact_force_n - loop.contact_force_n).max() < 1e-6
        assert batch.peak_contact_force_n > 50.0  # N: the head hits the table
        assert (batch.contact_force_n[: strike.n_steps // 2] == 0.0).all()  # not lifting
    first, second = records["exact"]
    assert np.abs(first.contact_force_n - second.contact_force_n).max() > 1.0  # N: not shared


def test_hammer_scene_is_as_stated(hammer_scene) -> None:
    model = hammer_scene.model
    head, handle = HAMMER_16OZ.head, HAMMER_16OZ.handle
    assert math.isclose(head.mass_kg, 0.45359237)  # 16 oz
    assert math.isclose(
        head.mass_kg, STEEL_DENSITY_KG_M3 * math.pi * head.radius_m**2 * head.length_m
    )
    assert math.isclose(handle.mass_kg, 720.0 * math.pi * 0.014**2 * 0.25)  # hickory
    for name, part in (("hammer_head", head), ("hammer_handle", handle)):
        body = model.body(name)
        assert math.isclose(float(body.mass[0]), part.mass_kg, rel_tol=1e-12)
        stated = sorted(part.diag_inertia_kg_m2)
        assert np.allclose(sorted(body.inertia), stated, rtol=1e-9)
        geom = model.geom(name)
        assert np.allclose(geom.size[:2], [part.radius_m, part.length_m / 2.0])
    # Solid cylinders: the head's transverse inertia m (3 r^2 + h^2) / 12, by hand.
    r, h, m = head.radius_m, head.length_m, head.mass_kg
    assert math.isclose(head.transverse_inertia_kg_m2, m * (3 * r * r + h * h) / 12)
    data = hammer_scene.make_data()
    face = hammer_scene.home_ee_position_m()
    assert math.isclose(face[2] - table_top_z_m(hammer_scene), TABLE_BELOW_FACE_M, abs_tol=1e-9)
    assert data.ncon == 0  # at home the hammer is clear of the table
    assert hammer_scene.environment_bodies == ("table",)


def test_strike_stops_at_the_table(hammer_scene, strike) -> None:
    """The demonstration is clamped to the table top; the DMP rounds the stop off and dips
    under it by less than 1 mm (measured 0.77 mm)."""
    table = table_top_z_m(hammer_scene)
    times, demo = strike_demo(hammer_scene)
    assert demo[:, 2].min() == pytest.approx(table, abs=1e-12)  # m: never inside the table
    lowest = float(strike.p_d_m[:, 2].min())
    assert 0.0 < table - lowest < 1e-3  # m
    assert abs(strike.p_d_m[-1, 2] - table) < 2e-4  # m: it holds on the top
    n_pre = pre_contact_steps(strike, table)
    assert strike.p_d_m[n_pre - 1, 2] >= table > strike.p_d_m[n_pre, 2]
    touch = int(np.flatnonzero(demo[:, 2] <= table)[0])
    speed = (demo[touch - 2, 2] - demo[touch - 1, 2]) / (times[1] - times[0])
    assert speed > 0.3  # m/s: it strikes, it does not land (measured 0.48)


def test_obstacle_scene_blocks_the_first_reach() -> None:
    scene = load_robot("coman_arm_obstacle")
    base = load_robot("coman_arm")
    assert np.allclose(scene.home_ee_position_m(), base.home_ee_position_m())
    (plan,) = plans_for(scene, [reach_dmp(scene, np.array([0.14, 0.0, 0.0]))])
    with make_engine(scene, gains=scene.gains["stiff"]) as sim:
        (record,) = sim.execute([plan], [plan.zero_tp(scene.dof)])
    first = int(np.flatnonzero(record.contact_force_n > 0.0)[0])
    travelled = record.p_m[first, 0] - base.home_ee_position_m()[0]
    assert abs(travelled - OBSTACLE_CONTACT_AFTER_M) < 5e-3  # m: where the box was put
    assert record.p_m[:, 0].max() - base.home_ee_position_m()[0] < 0.10  # stopped by it


def test_iiwa_scenes_load() -> None:
    iiwa_or_skip()
    for name in ("iiwa14_hammer", "iiwa14_obstacle"):
        scene = load_robot(name)
        assert scene.dof == 7 and scene.make_data().ncon == 0
    hammer = load_robot("iiwa14_hammer").model.body("hammer_head")
    assert math.isclose(float(hammer.mass[0]), HAMMER_16OZ.head.mass_kg)
