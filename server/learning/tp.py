"""Torque primitive (eq. 8-9): feedforward joint torques tau_f(s) on a time-driven phase s."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from server.learning.basis import RbfBasis
from server.learning.errors import InvalidInputError
from server.learning.phase import TorquePhase
from server.learning.validation import FloatArray, bounded_array, positive

ALPHA_S = 3.0
#: Far beyond any motor of the catalogue (the iiwa's largest limit is 320 N m): the bound
#: only keeps stored weights from overflowing when squared or summed.
MAX_ABS_W_NM = 1e6


@dataclass(frozen=True)
class TorquePrimitive:
    """tau_f,j(s) = sum_i psi_i(s) w_ij / sum_i psi_i(s)  (eq. 8).

    ``w`` Shape (M, N) [N m] for M joints and N bases; ``tau_s`` the execution time [s] the TP
    belongs to (eq. 9 is never slowed down, so a TP is only valid for this duration).
    """

    w: FloatArray
    tau_s: float
    alpha_s: float = ALPHA_S

    def __post_init__(self) -> None:
        w = bounded_array("tp.w", self.w, (None, None), MAX_ABS_W_NM, "N m")
        if w.shape[0] < 1 or w.shape[1] < 2:
            raise InvalidInputError("tp.w", f"needs >= 1 joint and >= 2 bases, got {w.shape}")
        object.__setattr__(self, "w", w)
        object.__setattr__(self, "tau_s", positive("tp.tau_s", self.tau_s))
        object.__setattr__(self, "alpha_s", positive("tp.alpha_s", self.alpha_s))

    @classmethod
    def zeros(
        cls, n_joints: int, n_basis: int, tau_s: float, alpha_s: float = ALPHA_S
    ) -> TorquePrimitive:
        return cls(w=np.zeros((n_joints, n_basis)), tau_s=tau_s, alpha_s=alpha_s)

    @property
    def n_joints(self) -> int:
        return int(self.w.shape[0])

    @property
    def n_basis(self) -> int:
        return int(self.w.shape[1])

    @property
    def basis(self) -> RbfBasis:
        return RbfBasis(self.n_basis, self.alpha_s)

    def phase(self, t_s: ArrayLike) -> FloatArray:
        """s(t) of eq. 9 for times [s] since the start of the execution."""
        return TorquePhase(self.alpha_s).s_of_time(t_s, self.tau_s)

    def __call__(self, s: ArrayLike) -> FloatArray:
        """tau_f(s) [N m]. Shape (M,) for a scalar phase, (..., M) for phases of shape (...)."""
        return self.basis.normalized(s) @ self.w.T

    def at_times(self, t_s: ArrayLike) -> FloatArray:
        """tau_f(s(t)) [N m]. Shape (..., M)."""
        return self(self.phase(t_s))

    def with_weights(self, w: ArrayLike) -> TorquePrimitive:
        return TorquePrimitive(
            w=np.asarray(w, dtype=np.float64), tau_s=self.tau_s, alpha_s=self.alpha_s
        )

    def to_dict(self) -> dict[str, Any]:
        return {"w": self.w.tolist(), "tau_s": self.tau_s, "alpha_s": self.alpha_s}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TorquePrimitive:
        try:
            return cls(w=data["w"], tau_s=data["tau_s"], alpha_s=data["alpha_s"])
        except KeyError as exc:
            raise InvalidInputError(f"tp.{exc.args[0]}", "missing") from None


def check_within_limits(
    tp: TorquePrimitive, limit_nm: ArrayLike, factor: float, field: str = "tp.w"
) -> None:
    """Raise unless every joint's weights stay within ``factor`` x its motor limit [N m].

    Eq. 8 is a normalised mixture, so tau_f never exceeds the largest |w| of a joint; a TP
    far beyond what the motor can give was not learned on this robot.
    """
    limits = np.asarray(limit_nm, dtype=np.float64)
    peaks = np.abs(tp.w).max(axis=1)
    over = np.flatnonzero(peaks > factor * limits)
    if over.size:
        j = int(over[0])
        raise InvalidInputError(
            field,
            f"joint {j} weights reach {peaks[j]:.3g} N m, over {factor:g}x its motor limit "
            f"of {limits[j]:g} N m",
        )
