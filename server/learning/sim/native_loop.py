"""The exact engine's per-step loop run by the compiled core (server/learning/native).

:class:`NativeLoop` owns one MjData per simulation and hands the core raw pointers: MuJoCo's
structs (``._address``) and the numpy arrays the engine lays out before its loop. The core
writes the records and the weights in place; the engine then builds its records from them
exactly as after its numpy loop (sim/engine.py).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

import mujoco
import numpy as np

from server.learning.impedance import PINV_DAMPING_M2
from server.learning.learning_signal import LearningGains
from server.learning.native.layout import CmpGroup
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.steppers import chain_joints


@dataclass
class GroupArrays:
    """What the loop reads (plans, gains, limits) and writes (records, W) for one group.

    The plans' arrays one per simulation (the numpy loop stacks them, the core reads each
    in place); the records (B, L, ...), one simulation's contiguous. All C-contiguous float64."""

    p_d_m: list[np.ndarray]  # [b] (L, 3)
    p_dot_d_m_s: list[np.ndarray]
    p_ddot_d_m_s2: list[np.ndarray]
    psi_n: list[np.ndarray]  # [b] (L, N)
    step_gain: list[np.ndarray]  # [b] (L, N), zero where b does not learn
    q0_rad: np.ndarray  # (B, nq)
    tau_max_nm: np.ndarray  # (M,)
    limit_w_nm: np.ndarray  # (B, M)
    W: np.ndarray  # (B, M, N), updated in place
    p_rec_m: np.ndarray  # (B, L, 3)
    q_rec_rad: np.ndarray  # (B, L, nq)
    tau_rec_nm: np.ndarray  # (B, L, M): the command (the core writes it saturated)
    force_rec_n: np.ndarray  # (B, L)


def supports(plant: ImpedancePlant) -> bool:
    """The core's model conditions: the batch backend's (hinge joints, one dof each) and
    MuJoCo's double precision."""
    model = plant.model
    return (
        bool(np.all(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE))
        and model.nv == model.njnt == model.nq
        and np.dtype(mujoco.MJTNUM_DTYPE) == np.float64
    )


def _address(name: str, array: np.ndarray) -> int:
    if array.dtype != np.float64 or not array.flags.c_contiguous:
        raise ValueError(f"{name}: the core needs a C-contiguous float64 array")
    return int(array.ctypes.data)


class NativeLoop:
    """B simulations of ``plant``'s model, each its own MjData, stepped by the core."""

    def __init__(self, lib: ctypes.CDLL, plant: ImpedancePlant, nsim: int) -> None:
        self.lib = lib
        self.plant = plant
        self.datas = [mujoco.MjData(plant.model) for _ in range(nsim)]
        self._data_ptrs = (ctypes.c_void_p * nsim)(*(d._address for d in self.datas))
        self._side = np.ascontiguousarray(plant.contacts.side, dtype=np.int8)
        # hinge joints only (supports): joint j is dof j
        self._chain = chain_joints(plant.model, plant.ee_body_id).astype(np.int8)
        self._key = int(plant.model.key("home").id)

    def run(
        self,
        arrays: GroupArrays,
        signal: LearningGains | None,
        *,
        nthread: int,
        anti_windup: bool,
        learn_in_contact: bool,
    ) -> np.ndarray:
        """Runs every step of the group; returns Shape (B,) bool: the failed simulations."""
        plant, law = self.plant, self.plant.law
        g = law.gains
        B, (L, _) = len(arrays.p_d_m), arrays.p_d_m[0].shape
        failed = np.zeros(B, dtype=np.intc)
        group = CmpGroup()
        group.model = plant.model._address
        group.datas = ctypes.addressof(self._data_ptrs)
        ints = {
            "nsim": B,
            "n_steps": L,
            "n_joints": plant.n_joints,
            "n_basis": arrays.W.shape[2],
            "nthread": nthread,
            "key_home": self._key,
            "site_ee": plant.ee_site_id,
            "learning": signal is not None,
            "anti_windup": anti_windup,
            "learn_in_contact": learn_in_contact,
            "touches": plant.contacts.any,
        }
        doubles = {
            "dt_s": plant.timestep_s,
            "kp_n_per_m": g.kp_n_per_m,
            "kd_ns_per_m": g.kd_ns_per_m,
            "kn_nms_per_rad": g.kn_nms_per_rad,
            "ki": g.ki,
            "kq_nm_per_rad": g.kq_nm_per_rad,
            "alpha_t": 0.0 if signal is None else signal.alpha_t,
            "beta_t": 0.0 if signal is None else signal.beta_t,
            "pinv_damping_m2": PINV_DAMPING_M2,
        }
        for name, value in ints.items():
            setattr(group, name, int(value))
        for name, value in doubles.items():
            setattr(group, name, float(value))
        for name in CmpGroup.ARRAYS:
            setattr(group, name, _address(name, getattr(arrays, name)))
        rows = []  # the address arrays, alive until the call returns
        for name in CmpGroup.PER_SIM:
            row = (ctypes.c_void_p * B)(*(_address(name, a) for a in getattr(arrays, name)))
            rows.append(row)
            setattr(group, name, ctypes.addressof(row))
        group.geom_side = self._side.ctypes.data
        group.on_chain = self._chain.ctypes.data
        group.failed = failed.ctypes.data
        self.lib.cmp_run_group(ctypes.byref(group))
        return failed.astype(bool)
