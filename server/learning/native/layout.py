"""The ctypes mirror of ``CmpGroup`` in cmp_loop.cc: same fields, same order (the loader
checks the size). Arrays are C-contiguous float64 unless said; shapes as in the C source."""

from __future__ import annotations

import ctypes

_P = ctypes.POINTER(ctypes.c_double)
_INTS = (
    "nsim",
    "n_steps",
    "n_joints",
    "n_basis",
    "nthread",
    "key_home",
    "site_ee",
    "learning",
    "anti_windup",
    "learn_in_contact",
    "touches",
)
_DOUBLES = (
    "dt_s",
    "kp_n_per_m",
    "kd_ns_per_m",
    "kn_nms_per_rad",
    "ki",
    "kq_nm_per_rad",
    "alpha_t",
    "beta_t",
    "pinv_damping_m2",
)
_INPUTS = (
    "p_d_m",
    "p_dot_d_m_s",
    "p_ddot_d_m_s2",
    "psi_n",
    "step_gain",
    "q0_rad",
    "tau_max_nm",
    "limit_w_nm",
)
_OUTPUTS = ("W", "p_rec_m", "q_rec_rad", "tau_rec_nm", "force_rec_n")


class CmpGroup(ctypes.Structure):
    _fields_ = [
        ("model", ctypes.c_void_p),
        ("datas", ctypes.POINTER(ctypes.c_void_p)),
        *((name, ctypes.c_int) for name in _INTS),
        *((name, ctypes.c_double) for name in _DOUBLES),
        *((name, _P) for name in _INPUTS),
        ("geom_side", ctypes.POINTER(ctypes.c_byte)),
        ("on_chain", ctypes.POINTER(ctypes.c_byte)),
        *((name, _P) for name in _OUTPUTS),
        ("failed", ctypes.POINTER(ctypes.c_int)),
    ]

    INTS = _INTS
    DOUBLES = _DOUBLES
    ARRAYS = _INPUTS + _OUTPUTS
