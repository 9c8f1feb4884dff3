"""Position inverse kinematics of a robot's end-effector site (postures, workspace checks).

``solve_position_ik`` is the full IK of one point; ``DlsTracker`` the damped least-squares step
that ``server.learning.workspace`` builds start postures and path checks on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from server.learning.errors import InvalidInputError
from server.learning.robots.robot import Robot
from server.learning.validation import FloatArray, finite_array


def site_jacobian(model: mujoco.MjModel, data: mujoco.MjData, site_id: int) -> FloatArray:
    """Translational Jacobian of a site, world frame. Shape (3, nv) [m/rad].

    Needs ``data`` after mj_kinematics + mj_comPos (or mj_forward).
    """
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, site_id)
    return jacp


def joint_limits_rad(model: mujoco.MjModel) -> tuple[FloatArray, FloatArray]:
    """(lower, upper) Shape (njnt,) [rad]: -inf/+inf for an unlimited joint, whose range
    MuJoCo leaves at [0, 0] (a registered arm's continuous joints, e.g. the Kinova Gen3's)."""
    limited = np.asarray(model.jnt_limited, dtype=bool)
    lo = np.where(limited, model.jnt_range[:, 0], -np.inf)
    hi = np.where(limited, model.jnt_range[:, 1], np.inf)
    return lo, hi


@dataclass(frozen=True)
class IkResult:
    """``qpos`` Shape (nq,) [rad]; ``error_m`` final position error norm [m]."""

    qpos: FloatArray
    error_m: float
    iterations: int

    def joint_margins_rad(self, model: mujoco.MjModel) -> FloatArray:
        """Distance of each joint to its nearer limit. Shape (nq,) [rad] (hinge joints only;
        inf for an unlimited one)."""
        lo, hi = joint_limits_rad(model)
        return np.asarray(np.minimum(self.qpos - lo, hi - self.qpos))


def solve_position_ik(
    robot: Robot,
    p_target_m: ArrayLike,
    *,
    q_init: ArrayLike | None = None,
    q_rest: ArrayLike | None = None,
    damping: float = 1e-3,
    posture_gain: float = 0.1,
    tol_m: float = 1e-7,
    max_iter: int = 500,
) -> IkResult:
    """Damped least squares on the ee site to ``p_target_m`` Shape (3,) (base frame) [m].

    Redundant DOF are pulled toward ``q_rest`` (default home) through the Moore-Penrose null
    space, so the solution is the posture a low-gain null-space damping would keep near.
    Joint limits are enforced by clipping each iterate.
    """
    model = robot.model
    target = robot.base_to_world(finite_array("p_target_m", p_target_m, (3,)))
    q = np.array(robot.home_qpos if q_init is None else q_init, dtype=np.float64)
    q_rest_arr = np.array(robot.home_qpos if q_rest is None else q_rest, dtype=np.float64)
    lo, hi = joint_limits_rad(model)
    data = mujoco.MjData(model)
    site_id = robot.ee_site_id
    err = np.inf
    for it in range(max_iter):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        e = target - data.site_xpos[site_id]
        err = float(np.linalg.norm(e))
        if err < tol_m:
            return IkResult(q, err, it)
        J = site_jacobian(model, data, site_id)
        dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(3), e)
        # The exact projector (not the controller's damped one): the IK converges to 1e-7 m.
        N = np.eye(model.nv) - np.linalg.pinv(J) @ J
        dq += N @ (posture_gain * (q_rest_arr - q))
        q = np.clip(q + dq, lo, hi)
    return IkResult(q, err, max_iter)


#: Joint limits are kept this far inside [rad] by a start posture and a path check: the
#: impedance-controlled arm overshoots its desired posture a little, and a joint pressed on
#: its limit is a contact the TP would have to learn.
JOINT_MARGIN_RAD = 0.05
_PROJECTION_DAMPING = 1e-12 * np.eye(3)


class DlsTracker:
    """Damped least-squares steps of a robot's end-effector site toward targets, the joints
    kept inside their ranges narrowed by ``margin_rad`` (hinge joints, nq == nv).

    One step from q: the joints held at a bound whose step would push them further out are
    frozen (their columns of J dropped, a one-pass active set, so a redundant arm slides
    along the bound instead of stalling on it); then dq = J^T (J J^T + d^2 I)^-1 e plus a
    null-space pull ``posture_gain`` (q_rest - q), and q + dq is clipped to the bounds.
    """

    def __init__(self, robot: Robot, *, margin_rad: float = 0.0, damping: float = 1e-3) -> None:
        model = robot.model
        if model.nq != model.nv or np.any(model.jnt_type != mujoco.mjtJoint.mjJNT_HINGE):
            raise InvalidInputError("robot", f"{robot.name}: hinge joints only (one dof each)")
        limited = model.jnt_limited.astype(bool)
        lo, hi = model.jnt_range[:, 0] + margin_rad, model.jnt_range[:, 1] - margin_rad
        if np.any(limited & (lo > hi)):
            raise InvalidInputError("margin_rad", f"{margin_rad} rad is wider than a joint range")
        self.robot, self.model = robot, model
        self.margin_rad = float(margin_rad)
        self.lo = np.where(limited, lo, -np.inf)
        self.hi = np.where(limited, hi, np.inf)
        self._data = mujoco.MjData(model)
        self._site = robot.ee_site_id
        self._jac = np.zeros((3, model.nv))
        self._damping = damping**2 * np.eye(3)

    def evaluate(self, q_rad: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(site position Shape (3,) world [m], its Jacobian Shape (3, nv) [m/rad]) at q."""
        data = self._data
        data.qpos[:] = q_rad
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_comPos(self.model, data)
        mujoco.mj_jacSite(self.model, data, self._jac, None, self._site)
        return data.site_xpos[self._site].copy(), self._jac.copy()

    def step(
        self,
        q_rad: FloatArray,
        e_m: FloatArray,
        J: FloatArray,
        *,
        q_rest_rad: FloatArray | None = None,
        posture_gain: float = 0.0,
    ) -> tuple[FloatArray, np.ndarray]:
        """(next posture Shape (nv,), the joints held at a bound Shape (nv,) bool) for the
        position error ``e_m`` Shape (3,) (world) at ``q_rad`` with Jacobian ``J``."""
        dq = J.T @ np.linalg.solve(J @ J.T + self._damping, e_m)
        held = ((q_rad <= self.lo) & (dq < 0.0)) | ((q_rad >= self.hi) & (dq > 0.0))
        free = ~held
        if held.any():
            J = J * free
            dq = J.T @ np.linalg.solve(J @ J.T + self._damping, e_m)
        if q_rest_rad is not None and posture_gain != 0.0:
            pull = posture_gain * (q_rest_rad - q_rad) * free
            # Projected with a negligible damping, not the step's: the pull then leaves no
            # position error behind (with d^2 = 1e-6 it left 1e-7 m on coman_arm).
            dq += pull - J.T @ np.linalg.solve(J @ J.T + _PROJECTION_DAMPING, J @ pull)
        return np.clip(q_rad + dq * free, self.lo, self.hi), held


def smallest_singular_value_m(J: FloatArray) -> float:
    """sigma_min of a translational Jacobian Shape (3, nv) [m/rad]: 0 at a singular posture."""
    return float(np.sqrt(max(np.linalg.eigvalsh(J @ J.T)[0], 0.0)))


#: Below this smallest singular value of J [m/rad] a posture counts as singular: eq. 7's
#: task force then moves the end effector hardly at all along one direction. Both arms have
#: 0.13-0.30 at home and at least 0.07 along every path of the learning matrix; a stretched
#: arm falls to 0.
SINGULAR_SIGMA_M = 0.02
#: Null-space pull toward the rest posture per step (home for a start, the start on a path).
POSTURE_GAIN = 0.1

Reason = Literal["out_of_reach", "joint_limit", "singular"]


@dataclass(frozen=True)
class ReachFailure:
    """Why sample ``index`` of a path (0: its start) cannot be reached: ``reason``,
    the position error left ``error_m`` [m], the target ``target_m`` Shape (3,) (base frame)
    and ``detail``, a sentence for a person ("out of reach by 12.3 mm: joint ...")."""

    index: int
    reason: Reason
    error_m: float
    target_m: FloatArray
    detail: str
    time_s: float | None = None

    def message(self) -> str:
        at = ", ".join(f"{v:.4f}" for v in self.target_m)
        when = "" if self.time_s is None else f" (t = {self.time_s:.3f} s)"
        return f"sample {self.index}{when} at ({at}) m: {self.detail}"


@dataclass(frozen=True)
class Reach:
    """Where ``reach_target`` ended: posture ``q`` Shape (nv,), the error left [m], the
    smallest singular value of J there [m/rad], the steps taken; ``failure`` (reason, a
    sentence) unless reached."""

    q: FloatArray
    error_m: float
    sigma_m: float
    iterations: int
    failure: tuple[Reason, str] | None


def reach_target(
    tracker: DlsTracker,
    q: FloatArray,
    target_world: FloatArray,
    q_rest: FloatArray,
    *,
    steps: int,
    stop_m: float,
    tol_m: float,
) -> Reach:
    """Up to ``steps`` steps from ``q`` toward ``target_world`` Shape (3,) (stopping within
    ``stop_m``), pulled toward ``q_rest`` in the null space; the result is reached within
    ``tol_m`` at a posture that is not singular, or says why not."""
    for it in range(steps + 1):
        p, J = tracker.evaluate(q)
        e = target_world - p
        err = float(np.linalg.norm(e))
        if err <= stop_m or it == steps:
            break
        q, _ = tracker.step(q, e, J, q_rest_rad=q_rest, posture_gain=POSTURE_GAIN)
    sigma = smallest_singular_value_m(J)
    if err <= tol_m:
        if sigma >= SINGULAR_SIGMA_M:
            return Reach(q, err, sigma, it, None)
        why = f"reached only at a singular posture ({_sigma_text(sigma)})"
        return Reach(q, err, sigma, it, ("singular", why))
    missed = f"out of reach by {err * 1e3:.1f} mm"
    _, held = tracker.step(q, e, J)
    if held.any():
        j = int(np.flatnonzero(held)[0])
        bound = tracker.lo[j] if q[j] <= tracker.lo[j] else tracker.hi[j]
        lo, hi = tracker.model.jnt_range[j]
        joint = tracker.robot.joint_names[j]
        why = (
            f"{missed}: joint {joint} is at its limit ({bound:.3f} rad, its range "
            f"[{lo:.3f}, {hi:.3f}] rad less a {tracker.margin_rad:g} rad margin)"
        )
        return Reach(q, err, sigma, it, ("joint_limit", why))
    if sigma < SINGULAR_SIGMA_M:
        return Reach(
            q,
            err,
            sigma,
            it,
            ("singular", f"{missed} at a singular posture ({_sigma_text(sigma)})"),
        )
    return Reach(q, err, sigma, it, ("out_of_reach", missed))


def _sigma_text(sigma_m: float) -> str:
    return (
        f"smallest singular value of J {sigma_m * 1e3:.1f} mm/rad, below {SINGULAR_SIGMA_M * 1e3:g}"
    )
