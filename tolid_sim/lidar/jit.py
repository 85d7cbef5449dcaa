"""The one way LiDAR code compiles a loop: ``@njit``, numba's ``njit`` with the options every sweep
kernel needs.

- ``nogil``: the compiled call releases the GIL, so the per-thread chunks of a sweep run in parallel;
- ``cache``: compiled once per machine and kept next to the module (``__pycache__``; numba falls back
  to its user cache directory where that is read-only), so later processes load it in milliseconds;
- ``error_model="numpy"``: float division by zero gives inf/nan as in numpy instead of raising.
"""

from __future__ import annotations

import functools

import numba

njit = functools.partial(numba.njit, cache=True, nogil=True, error_model="numpy")

njit_inline = functools.partial(njit, inline="always")
"""``@njit`` inlined into its callers at numba's IR level: a helper called per ray with array arguments
otherwise costs an atomic reference-count increment and decrement per array and call (``NRT_incref``/
``NRT_decref``, opaque to LLVM); perf showed them at ~20 % of the sweep kernel's samples (pandaset64).
Inlining removes them where numba's reference-count pruning then pairs them up (the same arithmetic, so
the same bits); where it does not (a helper with a loop, called in a loop), give the helper scalars
only, as :func:`.kernels._try_echo`."""
