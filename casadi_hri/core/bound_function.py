"""Calling a ``casadi.Function`` in a loop without converting NumPy arrays to and from ``casadi.DM``.

Each conversion costs 20-60 µs per argument: 0.4-0.6 ms of a 3-4 ms compiled window solve with its 14 inputs and
outputs (results/call_overhead.md). A ``casadi.FunctionBuffer`` bound to NumPy arrays once costs about 1 µs a call.
"""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca
import numpy as np

from casadi_hri.exceptions import ConfigError


class BoundFunction:
    """A Function whose inputs and outputs are NumPy arrays bound to it once.

    Write the inputs into ``inputs[name]``, call, read ``outputs[name]``: flat arrays of the nonzeros, column-major
    for matrices, overwritten by the next call. ``evaluate()`` is the same call without ``__call__``'s Python frame
    (for the planner's per-window calls, which run with cold caches).

    Args:
        function: the Function (dense inputs and outputs).
        outputs: arrays to write outputs into, by name (contiguous float64 of the output's size, e.g. slices of a
            parameter vector); the others get their own arrays.
    """

    def __init__(self, function: ca.Function, outputs: Mapping[str, np.ndarray] | None = None) -> None:
        self._buffer, self.evaluate = function.buffer()  # (no reference to the Python Function is kept)
        given = dict(outputs or {})
        self.inputs = {name: np.zeros(function.nnz_in(i)) for i, name in enumerate(function.name_in())}
        self.outputs = {
            name: given.pop(name) if name in given else np.zeros(function.nnz_out(i))
            for i, name in enumerate(function.name_out())
        }
        if given:
            raise ConfigError(f"{function.name()} has no output(s) {list(given)}")
        for i, (name, array) in enumerate(self.outputs.items()):
            if array.dtype != np.float64 or array.size != function.nnz_out(i) or not array.flags.c_contiguous:
                raise ConfigError(f"output {name!r} needs a contiguous float64 array of {function.nnz_out(i)} entries")
        for i, array in enumerate(self.inputs.values()):
            self._buffer.set_arg(i, memoryview(array))
        for i, array in enumerate(self.outputs.values()):
            self._buffer.set_res(i, memoryview(array))

    def __call__(self) -> None:
        """Evaluate the function on ``inputs`` into ``outputs``."""
        self.evaluate()

    def stats(self) -> dict:
        """The function's statistics; the call counters and timers add up over the calls of this object."""
        return self._buffer.stats()
