"""Every navigation method by name, in one place: the navigator's own (``kf``, ``ukf``) and the
LSSVM-NARX/KF family of the paper, which ``fusion.hybrid`` registers with the navigator. Callers that pick
a method by name (``navhil evaluate``, ``navhil log``) import this module, never the registry's parts."""

from __future__ import annotations

from fusion import hybrid
from fusion.navigator import METHODS, NavConfig, Navigator, imu_rate, run

__all__ = ["METHODS", "NavConfig", "Navigator", "hybrid", "imu_rate", "names", "run"]


def names() -> list[str]:
    """The method names, sorted."""
    return sorted(METHODS)
