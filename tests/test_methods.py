"""The method registry: names compose as [DENOISE-]CORE[-AID...], every name the README uses is one, and
nothing needs importing first for a name to work."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from fusion import methods
from fusion.kf import Kf
from fusion.navigator import MethodParts, NavConfig
from fusion.ukf import Ukf

ROOT = Path(__file__).resolve().parents[1]
README_NAMES = ("kf", "ukf", "rbf-kf", "lssvm-narx-kf", "wavelet-lssvm-narx-kf", "eitf-lssvm-narx-kf",
                "eitf-lssvm-narx-kf-nhc", "lssvm-narx-kf-nhc", "kf-nhc", "eitf-ay-lssvm-narx-kf",
                "eitf-ay-lssvm-narx-kf-nhc")


def test_every_name_of_the_readme_parses_into_its_parts() -> None:
    assert set(README_NAMES) <= set(methods.names())
    m = methods.parse("eitf-ay-lssvm-narx-kf-nhc")
    assert (m.denoise, m.core, m.aids, m.learner, m.constrained) == ("eitf-ay", "lssvm-narx-kf", ("nhc",),
                                                                      "lssvm", True)
    assert methods.parse("kf").plain and not methods.parse("kf-nhc").plain
    assert methods.parse("ukf-nhc").filter is Ukf and methods.parse("eitf-rbf-kf").filter is Kf


def test_names_and_parts_go_both_ways() -> None:
    for m in methods.composed():
        assert methods.parse(m.name) == m
    # no de-noiser or three, four cores, and each subset of the two aids (nhc, odo)
    assert len(methods.composed()) == len({m.name for m in methods.composed()}) == 4 * 4 * 4


def test_the_wheel_speed_aid_composes_after_the_constraints() -> None:
    m = methods.parse("eitf-ay-lssvm-narx-kf-nhc-odo")
    assert (m.denoise, m.core, m.aids, m.constrained, m.odometer) == ("eitf-ay", "lssvm-narx-kf",
                                                                       ("nhc", "odo"), True, True)
    assert methods.parse("kf-odo").odometer and not methods.parse("kf-odo").constrained
    assert methods.uses_wheel_speed("kf-nhc-odo") and not methods.uses_wheel_speed("kf-nhc")
    assert not methods.uses_wheel_speed("nope-odo")
    parts = methods.build("kf-odo", NavConfig())
    assert parts.speeds and not methods.build("kf-nhc", NavConfig()).speeds


@pytest.mark.parametrize("name", ["", "nope", "kf-kf", "eitf", "nhc", "kf-nhc-nhc", "eitf-eitf-kf", "-kf",
                                  "kf-", "KF", "wavelet-eitf-kf", "kf-odo-nhc", "kf-odo-odo"])
def test_what_is_not_a_composition_is_refused_with_the_known_names(name: str) -> None:
    with pytest.raises(methods.UnknownMethod, match="kf"):
        methods.parse(name)
    assert not methods.known(name)


def test_a_registered_name_comes_before_a_composed_one() -> None:
    methods.register("kf", lambda config: MethodParts(Ukf))
    try:
        assert methods.build("kf", NavConfig()).filter is Ukf
    finally:
        methods.unregister("kf")
    assert methods.build("kf", NavConfig()).filter is Kf


def test_a_hybrid_name_works_without_importing_the_registry_first() -> None:
    code = ("from fusion.navigator import Navigator, NavConfig; "
            "n = Navigator('eitf-lssvm-narx-kf-nhc', NavConfig()); print(type(n.parts.corrector).__name__)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "Hybrid", r.stderr


def test_navhil_evaluate_methods_list_prints_every_name() -> None:
    r = subprocess.run([sys.executable, "-m", "tools.cli", "evaluate", "--methods", "list"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    # a fresh process: the compositions, none of the variants other tests register in this one
    assert r.stdout.split() == sorted(m.name for m in methods.composed())
    assert set(README_NAMES) <= set(r.stdout.split())
    r = subprocess.run([sys.executable, "-m", "tools.cli", "evaluate"], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.startswith("navhil evaluate: give the capture"), r.stderr
