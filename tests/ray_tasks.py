"""Tasks for the Ray backend's tests (module-level, so that Ray workers import them)."""

from __future__ import annotations

from pathlib import Path


def square_or_fail(args: tuple[int, str, str]) -> int:
    """``x * x``; raises for ``x == 3`` when ``mode`` is ``always``, and the first time only
    (a marker file under ``folder`` remembers) when it is ``once``."""
    x, mode, folder = args
    if x == 3:
        marker = Path(folder) / "failed-once"
        if mode == "always" or not marker.exists():
            marker.touch()
            raise RuntimeError(f"injected failure for x={x}")
    return x * x
