"""Gaussian-process generalization over a CMP database (eq. 15-16). Public names: see
:mod:`server.learning.generalize`."""
