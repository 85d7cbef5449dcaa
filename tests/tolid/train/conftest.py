"""Shared fixtures of the pretraining tests."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from tolid.cli import main


@pytest.fixture
def fails(capsys: pytest.CaptureFixture[str]) -> Callable[..., str]:
    """``fails(argv, *needles)``: ``tolid argv`` exits 2 with one ``error: ...`` line on stderr holding every
    needle; returns that line."""

    def check(argv: list[str], *needles: str) -> str:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: "), err
        for needle in needles:
            assert needle in err[0], err[0]
        return err[0]

    return check
