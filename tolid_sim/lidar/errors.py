"""Errors raised by the LiDAR emulation (one-line messages; the CLIs print them without a traceback)."""

from __future__ import annotations

from ..errors import UserError


class LidarError(UserError):
    """A LiDAR spec, backend choice or scene the ray caster cannot work with."""


class BackendUnavailable(LidarError):
    """The requested ray-casting backend is unknown or its package is not installed."""
