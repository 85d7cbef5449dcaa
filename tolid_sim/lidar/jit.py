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
