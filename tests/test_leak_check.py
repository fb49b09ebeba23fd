"""The leak check itself: a test that leaves a Zenoh session, a virtual CAN bus or a child
process behind fails, with what it left named, and the next test is not blamed."""

from __future__ import annotations

import pytest

from tests.conftest import ROOT

pytest_plugins = ["pytester"]

INNER = """
import subprocess, sys, time

import can
import zenoh

from tests.conftest import _no_leaks  # noqa: F401  (the autouse fixture under test)

KEEP = []


def test_leaks_a_zenoh_session():
    KEEP.append(zenoh.open(zenoh.Config()))


def test_leaks_a_virtual_bus():
    KEEP.append(can.Bus(interface="virtual", channel="leak-check"))


def test_leaks_a_child():
    KEEP.append(subprocess.Popen([sys.executable, "-c", "import time; time.sleep(20)"]))


def test_clean_after_them():
    s = zenoh.open(zenoh.Config())
    s.close()
"""


def test_a_leak_fails_the_test_that_made_it(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytester.makepyfile(test_inner=INNER)
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    res = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-p", "no:xdist", "-q")
    out = res.stdout.str()
    res.assert_outcomes(passed=4, errors=3)
    assert "the test left Zenoh sessions open" in out
    assert "the test left python-can virtual buses open: {'leak-check': 1}" in out
    assert "the test left child processes running" in out
