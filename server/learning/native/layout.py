"""The ctypes mirror of ``CmpGroup`` in cmp_loop.cc: same fields, same order (the loader
checks the size). Arrays are C-contiguous float64 unless said; shapes as in the C source."""

from __future__ import annotations

import ctypes

#: Every array is passed as its address (numpy's ``.ctypes.data``): a third of data_as's cost.
_P = ctypes.c_void_p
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
#: One array per simulation each: passed as an array of B pointers.
_PER_SIM = ("p_d_m", "p_dot_d_m_s", "p_ddot_d_m_s2", "psi_n", "step_gain")
_INPUTS = (
    "q0_rad",
    "tau_max_nm",
    "limit_w_nm",
)
_OUTPUTS = ("W", "p_rec_m", "q_rec_rad", "tau_rec_nm", "force_rec_n")


class CmpGroup(ctypes.Structure):
    _fields_ = [
        ("model", ctypes.c_void_p),
        ("datas", _P),  # an array of B MjData addresses
        *((name, ctypes.c_int) for name in _INTS),
        *((name, ctypes.c_double) for name in _DOUBLES),
        *((name, _P) for name in _PER_SIM),  # each an array of B addresses
        *((name, _P) for name in _INPUTS),
        ("geom_side", _P),  # int8
        ("on_chain", _P),  # int8
        *((name, _P) for name in _OUTPUTS),
        ("failed", _P),  # int32
    ]

    INTS = _INTS
    DOUBLES = _DOUBLES
    PER_SIM = _PER_SIM
    ARRAYS = _INPUTS + _OUTPUTS
