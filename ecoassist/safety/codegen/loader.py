"""The generated C in the loop: a compiled libecbf.so called through ctypes."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from ecoassist.safety.qp import N_IN, N_OUT

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


class CLibrary:
    """The generated C through ctypes: one state (preallocated buffers, no numpy) or a batch.

    One instance is not thread-safe (it reuses its buffers); the C itself is re-entrant.
    """

    def __init__(self, path: Path, qp: bool = False, n_in: int = N_IN) -> None:
        self.path = Path(path)
        self.n_in = n_in  # N_IN, or one more for a filter that reads the actuator's delivered torque
        self._lib = ctypes.CDLL(str(self.path))
        one = self._lib.ecbf_filter_qp if qp else self._lib.ecbf_filter
        batch = self._lib.ecbf_filter_qp_batch if qp else self._lib.ecbf_filter_batch
        one.restype = batch.restype = ctypes.c_int
        one.argtypes = None  # called only with the two buffers below; ctypes skips its per-call argument checks
        batch.argtypes = (ctypes.c_long, _DOUBLE_P, _DOUBLE_P)
        self._one, self._batch = one, batch
        self._in = (ctypes.c_double * n_in)()
        self._out = (ctypes.c_double * N_OUT)()

    def __call__(self, values: tuple[float, ...]) -> list[float]:
        """One state: N_IN floats -> N_OUT floats."""
        self._in[:] = values
        self._one(self._in, self._out)
        return self._out[:]

    def batch(self, inputs: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(inputs, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.n_in:
            raise ValueError(f"inputs must be n x {self.n_in}, got {x.shape}")
        out = np.empty((x.shape[0], N_OUT))
        self._batch(x.shape[0], x.ctypes.data_as(_DOUBLE_P), out.ctypes.data_as(_DOUBLE_P))
        return out
