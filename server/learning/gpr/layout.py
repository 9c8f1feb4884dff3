"""The GPR output vector of eq. 16: a learned CMP flattened to [w_q, w_tau, g, y0, log tau].

Durations enter as log tau so that a predicted duration is always positive; their predictive
std is mapped back to seconds to first order (sigma_tau = tau sigma_log_tau). Everything a
CMP has that is not in the vector (alpha_z, beta_z, alpha_x, alpha_s) must agree between the
examples: those constants define what the weights mean, so differing ones are refused.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.learning.cmp import Cmp
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.tp import TorquePrimitive
from server.learning.validation import FloatArray

_DMP_CONSTANTS = ("alpha_z", "beta_z", "alpha_x")


@dataclass(frozen=True)
class CmpStd:
    """Predictive standard deviation of a generalized CMP, in the units of each field.

    ``dmp_w`` Shape (D, N) (units of the forcing term), ``tp_w`` Shape (M, N_tp) [N m],
    ``g``, ``y0`` Shape (D,) [m], ``dmp_tau_s``, ``tp_tau_s`` [s]. Zero where all examples agree.
    """

    dmp_w: FloatArray
    tp_w: FloatArray
    g: FloatArray
    y0: FloatArray
    dmp_tau_s: float
    tp_tau_s: float

    def to_dict(self) -> dict[str, Any]:
        """Same nesting as ``Cmp.to_dict()``: ``{"dmp": {...}, "tp": {...}}``."""
        return {
            "dmp": {
                "w": self.dmp_w.tolist(),
                "g": self.g.tolist(),
                "y0": self.y0.tolist(),
                "tau_s": self.dmp_tau_s,
            },
            "tp": {"w": self.tp_w.tolist(), "tau_s": self.tp_tau_s},
        }


@dataclass(frozen=True)
class OutputLayout:
    """Where each CMP field sits in the output vector. Built from one template example."""

    n_dof: int
    n_dmp_basis: int
    n_joints: int
    n_tp_basis: int
    dmp_constants: tuple[float, float, float]
    alpha_s: float

    @classmethod
    def of(cls, template: Cmp, field: str = "examples[0]") -> OutputLayout:
        if template.tp is None:
            raise InvalidInputError(f"{field}.tp", "missing: only learned CMPs generalize")
        dmp, tp = template.dmp, template.tp
        constants = (dmp.alpha_z, dmp.beta_z, dmp.alpha_x)
        return cls(dmp.n_dof, dmp.n_basis, tp.n_joints, tp.n_basis, constants, tp.alpha_s)

    @property
    def n_outputs(self) -> int:
        return self.n_dof * self.n_dmp_basis + self.n_joints * self.n_tp_basis + 2 * self.n_dof + 2

    def _offsets(self) -> tuple[int, int, int, int]:
        """Ends of the dmp.w, tp.w, g and y0 blocks; the two log durations follow."""
        end_dmp = self.n_dof * self.n_dmp_basis
        end_tp = end_dmp + self.n_joints * self.n_tp_basis
        return end_dmp, end_tp, end_tp + self.n_dof, end_tp + 2 * self.n_dof

    def check(self, example: Cmp, field: str) -> None:
        """Raise unless ``example`` is learned and shaped like the template."""
        if not isinstance(example, Cmp):
            raise InvalidInputError(field, "must be a Cmp")
        if example.tp is None:
            raise InvalidInputError(f"{field}.tp", "missing: only learned CMPs generalize")
        if example.dmp.w.shape != (self.n_dof, self.n_dmp_basis):
            raise InvalidInputError(
                f"{field}.dmp.w",
                f"shape {example.dmp.w.shape} differs from {(self.n_dof, self.n_dmp_basis)}",
            )
        if example.tp.w.shape != (self.n_joints, self.n_tp_basis):
            raise InvalidInputError(
                f"{field}.tp.w",
                f"shape {example.tp.w.shape} differs from {(self.n_joints, self.n_tp_basis)}",
            )
        for name, want in zip(_DMP_CONSTANTS, self.dmp_constants, strict=True):
            got = getattr(example.dmp, name)
            if got != want:
                raise InvalidInputError(f"{field}.dmp.{name}", f"{got} differs from {want}")
        if example.tp.alpha_s != self.alpha_s:
            raise InvalidInputError(
                f"{field}.tp.alpha_s", f"{example.tp.alpha_s} differs from {self.alpha_s}"
            )

    def vector(self, example: Cmp) -> FloatArray:
        """The outputs of eq. 16 for one (checked) example. Shape (n_outputs,)."""
        assert example.tp is not None  # guaranteed by check()
        dmp, tp = example.dmp, example.tp
        return np.concatenate(
            [dmp.w.ravel(), tp.w.ravel(), dmp.g, dmp.y0, [np.log(dmp.tau_s), np.log(tp.tau_s)]]
        )

    def to_cmp(self, y: FloatArray, c: FloatArray, metadata: Mapping[str, Any]) -> Cmp:
        end_dmp, end_tp, end_g, end_y0 = self._offsets()
        alpha_z, beta_z, alpha_x = self.dmp_constants
        dmp = Dmp(
            w=y[:end_dmp].reshape(self.n_dof, self.n_dmp_basis),
            y0=y[end_g:end_y0],
            g=y[end_tp:end_g],
            tau_s=float(np.exp(y[end_y0])),
            alpha_z=alpha_z,
            beta_z=beta_z,
            alpha_x=alpha_x,
        )
        tp = TorquePrimitive(
            w=y[end_dmp:end_tp].reshape(self.n_joints, self.n_tp_basis),
            tau_s=float(np.exp(y[end_y0 + 1])),
            alpha_s=self.alpha_s,
        )
        return Cmp(dmp=dmp, tp=tp, c=c, metadata=metadata)

    def to_std(self, y_std: FloatArray, y_mean: FloatArray) -> CmpStd:
        """Per-output std (log durations included) -> original units."""
        end_dmp, end_tp, end_g, end_y0 = self._offsets()
        tau_dmp, tau_tp = np.exp(y_mean[end_y0 : end_y0 + 2])
        return CmpStd(
            dmp_w=y_std[:end_dmp].reshape(self.n_dof, self.n_dmp_basis).copy(),
            tp_w=y_std[end_dmp:end_tp].reshape(self.n_joints, self.n_tp_basis).copy(),
            g=y_std[end_tp:end_g].copy(),
            y0=y_std[end_g:end_y0].copy(),
            dmp_tau_s=float(tau_dmp * y_std[end_y0]),
            tp_tau_s=float(tau_tp * y_std[end_y0 + 1]),
        )
