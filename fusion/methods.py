"""Every navigation method by name: one registry, and nothing is registered by importing anything.

A name composes as ``[DENOISE-]CORE[-AID...]``:

- DENOISE, the IMU stage: ``eitf`` (the paper's EITF on all six channels), ``eitf-ay`` (EITF on the
  accelerometers and the yaw gyro only, the roll and pitch gyros raw), ``wavelet`` (the paper's wavelet
  baseline); none: the raw samples.
- CORE: ``kf`` and ``ukf`` (the filters alone), ``rbf-kf`` and ``lssvm-narx-kf`` (the paper's learned
  models of the error KF2 cannot see, bridging GPS outages).
- AID: ``nhc`` (the land vehicle's non-holonomic constraint and zero-velocity updates at stops), ``odo``
  (the vehicle's wheel speed from its CAN bus, ``fusion.odometer``); in that order when both are named.

So ``eitf-lssvm-narx-kf`` is the paper's method, ``kf-nhc`` the KF with the constraints, ``kf-nhc-odo``
the KF with the constraints and the wheel speed, and ``eitf-ay-lssvm-narx-kf-nhc-odo`` all of them.
``register`` adds a method under a name of its own (a test's or a benchmark's variant); a registered name
takes precedence over a composed one.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

from fusion.kf import Kf
from fusion.navigator import MethodParts, NavConfig
from fusion.ukf import Ukf

# de-noising name -> (``fusion.denoise`` method, roll and pitch gyros left raw: ``fusion.imu_stage``)
IMU_STAGES: dict[str, tuple[str, bool]] = {"eitf": ("eitf", False), "eitf-ay": ("eitf", True),
                                           "wavelet": ("wavelet", False)}
# core name -> (filter class, learner: a ``fusion.hybrid`` regressor, or None)
CORES: dict[str, tuple[type[Kf], str | None]] = {"kf": (Kf, None), "ukf": (Ukf, None), "rbf-kf": (Kf, "rbf"),
                                                 "lssvm-narx-kf": (Kf, "lssvm")}
AIDS = ("nhc", "odo")

Factory = Callable[[NavConfig], MethodParts]
_REGISTERED: dict[str, Factory] = {}


class UnknownMethod(ValueError):
    """A name that is neither registered nor composed of known parts."""


@dataclass(frozen=True)
class Method:
    """A composed method: its de-noiser (or None), core and aids."""

    denoise: str | None
    core: str
    aids: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return "-".join([*([self.denoise] if self.denoise else []), self.core, *self.aids])

    @property
    def filter(self) -> type[Kf]:
        return CORES[self.core][0]

    @property
    def learner(self) -> str | None:
        return CORES[self.core][1]

    @property
    def constrained(self) -> bool:
        return "nhc" in self.aids

    @property
    def odometer(self) -> bool:
        """It takes the vehicle's wheel speed (a capture or a bus without one cannot run it)."""
        return "odo" in self.aids

    @property
    def plain(self) -> bool:
        """The filter alone: no IMU stage, no corrector."""
        return self.denoise is None and self.learner is None and not self.aids


def parse(name: str) -> Method:
    """The parts of a composed name; UnknownMethod when it is not one."""
    rest = name
    aids: list[str] = []
    while True:
        aid = next((a for a in AIDS if rest.endswith(f"-{a}")), None)
        if aid is None:
            break
        aids.insert(0, aid)
        rest = rest[: -len(aid) - 1]
    if len(set(aids)) != len(aids):
        raise UnknownMethod(f"unknown method {name!r}: an aid is named twice")
    if aids != sorted(aids, key=AIDS.index):
        raise UnknownMethod(f"unknown method {name!r}: name the aids as {'-'.join(AIDS)}")
    denoise = None
    for d in sorted(IMU_STAGES, key=len, reverse=True):  # eitf-ay before eitf
        if rest.startswith(f"{d}-"):
            denoise, rest = d, rest[len(d) + 1:]
            break
    if rest not in CORES:
        raise UnknownMethod(f"unknown method {name!r} (known: {', '.join(names())}; "
                            "a name is [DENOISE-]CORE[-AID...])")
    return Method(denoise, rest, tuple(aids))


def composed() -> list[Method]:
    """Every composition of the parts."""
    return [Method(d, c, tuple(a)) for d in (None, *IMU_STAGES) for c in CORES
            for n in range(len(AIDS) + 1) for a in itertools.combinations(AIDS, n)]


def names() -> list[str]:
    """Every method name: each composition of the parts, and the registered ones, sorted."""
    return sorted({*(m.name for m in composed()), *_REGISTERED})


def uses_wheel_speed(name: str) -> bool:
    """Method ``name`` takes the vehicle's wheel speed (a composed name with the ``odo`` aid)."""
    if name in _REGISTERED:
        return False
    try:
        return parse(name).odometer
    except UnknownMethod:
        return False


def known(name: str) -> bool:
    try:
        resolve(name)
    except UnknownMethod:
        return False
    return True


def resolve(name: str) -> Factory:
    """The factory of method ``name``: its parts for a navigator's config."""
    if name in _REGISTERED:
        return _REGISTERED[name]
    method = parse(name)
    if method.plain:
        return lambda config: MethodParts(method.filter)

    def factory(config: NavConfig) -> MethodParts:
        from fusion import hybrid  # the learners and de-noisers: loaded only by methods that use them

        return hybrid.method_parts(method, config)

    return factory


def build(name: str, config: NavConfig) -> MethodParts:
    """The navigator parts of method ``name``."""
    return resolve(name)(config)


def register(name: str, factory: Factory) -> None:
    """Add a method under ``name`` (it takes precedence over a composed name)."""
    _REGISTERED[name] = factory


def unregister(name: str) -> None:
    _REGISTERED.pop(name, None)
