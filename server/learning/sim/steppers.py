"""How the per-step engine advances B simulations: mujoco.batch, or plain MuJoCo per simulation.

Both give, at the state of step k, q and q_dot Shape (B, nv), the end-effector position p
Shape (B, 3) [m] and its translational Jacobian J Shape (B, 3, nv) (world == base frame),
and apply one torque command per simulation for one mj_step. In a scene with environment
bodies, both also give the contact force that each step applied (``sim/contact.py``).
"""

from __future__ import annotations

from typing import Protocol

import mujoco
import numpy as np
from mujoco.batch import Batch

from server.learning.sim.plant import ImpedancePlant
from server.learning.validation import FloatArray

Observation = tuple[FloatArray, FloatArray, FloatArray, FloatArray]
#: mjSTAGE_VEL, not POS: a persistent batch resumes its next step from the velocity stage
#: (measured: VEL costs what no stage costs, POS 1.5x).
_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)
_NONE = int(mujoco.mjtStage.mjSTAGE_NONE)
#: MuJoCo's warnings that mean a simulation went bad (it then resets it silently).
_BAD = [
    int(w)
    for w in (
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQPOS,
    )
]


class Stepper(Protocol):
    def reset(self, q0_rad: FloatArray) -> None:
        """Every simulation b at rest at posture ``q0_rad[b]`` (Shape (B, nq)), from the home
        keyframe (its other state), kinematics evaluated."""

    def observe(self) -> Observation:
        """(q, q_dot, p, J) at the current state."""

    def apply(self, tau_nm: FloatArray) -> None:
        """Set the motors to ``tau_nm`` Shape (B, M) and step once."""

    def failed(self) -> np.ndarray:
        """Shape (B,) bool: simulations that MuJoCo found unstable since the reset."""

    def contact_force_n(self) -> FloatArray:
        """|net contact force on the robot| during the last step [N]. Shape (B,) (a view)."""


def chain_joints(model: mujoco.MjModel, body_id: int) -> np.ndarray:
    """Shape (njnt,) bool: the joints that move ``body_id`` (on its path to the world)."""
    moving = np.zeros(model.njnt, dtype=bool)
    while body_id > 0:
        start, count = model.body_jntadr[body_id], model.body_jntnum[body_id]
        moving[start : start + count] = True
        body_id = int(model.body_parentid[body_id])
    return moving


class BatchStepper:
    """``mujoco.batch.Batch`` (persistent): every call steps all B simulations in C.

    Each step ends with the velocity stage at the new state (which the next step reuses), so
    p and every joint's world axis and anchor are current; for hinge joints the translational
    Jacobian of the site is then J[:, j] = axis_j x (p - anchor_j) (zero off the site's
    chain), the same columns as mj_jacSite without a second kinematics pass per step.
    In a scene, a step stops before the new state's stages, so that each simulation in
    contact still holds the contacts and constraint forces of that step; they are read
    from its MjData (the batch is persistent), then the stages run (``forward``). The
    trajectory is the same either way (tests/learning/test_contact.py).
    """

    def __init__(self, plant: ImpedancePlant, batch: Batch) -> None:
        model = plant.model
        if np.any(model.jnt_type != mujoco.mjtJoint.mjJNT_HINGE) or model.nv != model.njnt:
            raise ValueError("BatchStepper supports hinge joints only (one dof each)")
        self.batch = batch
        self.model = model
        self._contacts = plant.contacts if plant.contacts.any else None
        self._force = np.zeros(batch.nsim)
        self._scratch = mujoco.MjData(model) if self._contacts is not None else None
        self._ncon = batch.bind("ncon") if self._contacts is not None else None
        self._key = int(model.key("home").id)
        self._site = plant.ee_site_id
        chain = chain_joints(model, plant.ee_body_id)
        self._off_chain = None if chain.all() else (~chain)[None, :, None]
        self._qpos = batch.bind("qpos")
        self._qvel = batch.bind("qvel")
        self._ctrl = batch.bind("ctrl")
        self._site_xpos = batch.bind("site_xpos")
        self._xaxis = batch.bind("xaxis")
        self._xanchor = batch.bind("xanchor")
        # (a x r)_i = sum_jk eps_ijk a_j r_k: eps as a (9, 3) matrix over (j k, i).
        levi_civita = np.zeros((3, 3, 3))
        for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
            levi_civita[i, j, k], levi_civita[i, k, j] = 1.0, -1.0
        self._levi_civita = levi_civita.transpose(1, 2, 0).reshape(9, 3)
        # The bad-state counters as one live view: the engine asks after every step, and a
        # count over it costs a tenth of the fancy-indexed sum (1 us against 11 us).
        lo, hi = min(_BAD), max(_BAD) + 1
        assert hi - lo == len(_BAD)
        self._bad_counts = batch.warning[:, lo:hi, 0]
        self._none_failed = np.zeros(batch.nsim, dtype=bool)
        self._none_failed.setflags(write=False)

    def reset(self, q0_rad: FloatArray) -> None:
        # A reset computes no stage here: the postures are written to the state rows and
        # the forward pass runs once, on them (Batch.reset discards earlier writes).
        self.batch.reset(keyframe=self._key, stage=_NONE)
        self._qpos[:] = q0_rad
        self.batch.forward(stage=_VEL)
        self.batch.warning[...] = 0

    def observe(self) -> Observation:
        p = self._site_xpos[:, self._site]
        r = p[:, None, :] - self._xanchor
        # J^T rows axis x (p - anchor) as one product with the Levi-Civita symbol: a quarter
        # of np.cross's cost on these small arrays. Joints off the chain are masked to zero.
        outer = (self._xaxis[..., :, None] * r[..., None, :]).reshape(r.shape[0], -1, 9)
        JT = np.matmul(outer, self._levi_civita)
        if self._off_chain is not None:
            JT = np.where(self._off_chain, 0.0, JT)
        return self._qpos, self._qvel, p, JT.transpose(0, 2, 1)

    def apply(self, tau_nm: FloatArray) -> None:
        self._ctrl[:] = tau_nm
        if self._contacts is None:
            self.batch.step(stage=_VEL)
            return
        self.batch.step(stage=_NONE)
        self._force[:] = 0.0
        assert self._ncon is not None and self._scratch is not None
        for b in np.flatnonzero(self._ncon.reshape(-1) > 0):
            data = self.batch.get_data(int(b), self._scratch)
            self._force[b] = self._contacts.force_norm_n(self.model, data)
        self.batch.forward(stage=_VEL)

    def failed(self) -> np.ndarray:
        if not np.count_nonzero(self._bad_counts):
            return self._none_failed
        return np.asarray(self._bad_counts.sum(axis=1) > 0)

    def contact_force_n(self) -> FloatArray:
        return self._force


class LoopStepper:
    """One ``MjData`` per simulation: mj_step, then mj_kinematics, mj_comPos, mj_jacSite."""

    def __init__(self, plant: ImpedancePlant, nsim: int) -> None:
        self.model = plant.model
        self._key = int(plant.model.key("home").id)
        self._site = plant.ee_site_id
        self.datas = [mujoco.MjData(self.model) for _ in range(nsim)]
        nv = self.model.nv
        self._q = np.empty((nsim, nv))
        self._q_dot = np.empty((nsim, nv))
        self._p = np.empty((nsim, 3))
        self._J = np.empty((nsim, 3, nv))
        self._contacts = plant.contacts if plant.contacts.any else None
        self._force = np.zeros(nsim)

    def reset(self, q0_rad: FloatArray) -> None:
        for data, q0 in zip(self.datas, q0_rad, strict=True):
            mujoco.mj_resetDataKeyframe(self.model, data, self._key)
            data.qpos[:] = q0
            mujoco.mj_forward(self.model, data)

    def observe(self) -> Observation:
        for b, data in enumerate(self.datas):
            mujoco.mj_kinematics(self.model, data)
            mujoco.mj_comPos(self.model, data)
            mujoco.mj_jacSite(self.model, data, self._J[b], None, self._site)
            self._q[b], self._q_dot[b], self._p[b] = (
                data.qpos,
                data.qvel,
                data.site_xpos[self._site],
            )
        return self._q, self._q_dot, self._p, self._J

    def apply(self, tau_nm: FloatArray) -> None:
        for b, data in enumerate(self.datas):
            data.ctrl[:] = tau_nm[b]
            mujoco.mj_step(self.model, data)
            if self._contacts is not None:  # mj_step leaves the contacts of this step
                self._force[b] = self._contacts.force_norm_n(self.model, data)

    def failed(self) -> np.ndarray:
        return np.array([any(data.warning[w].number > 0 for w in _BAD) for data in self.datas])

    def contact_force_n(self) -> FloatArray:
        return self._force
