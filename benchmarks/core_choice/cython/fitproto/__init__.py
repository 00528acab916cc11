"""Prototype of fiberfill's fit kernel in Cython (see _fit.pyx)."""

from ._fit import SERIAL_FIBERS_BELOW, fit_fibers, fit_range

__all__ = ["fit_fibers", "fit_range", "SERIAL_FIBERS_BELOW"]
