"""``tests/scheduling.py`` itself, on a small suite of its own under ``-n 2 --dist loadgroup``:
the realtime tests all on one worker, a test id two tests share refused, and a session whose
workers collected a test it never ran fails, naming it."""

from __future__ import annotations

import pytest

from tests.conftest import ROOT

pytest_plugins = ["pytester"]

CONFTEST = """
import os
from pathlib import Path

import pytest

pytest_plugins = ["tests.scheduling"]


def pytest_configure(config):
    config.addinivalue_line("markers", "realtime: a whole rig")


def pytest_runtest_protocol(item):
    if item.name == "test_vanishes":  # as if lost between the workers and the controller
        return True
    return None


@pytest.fixture
def where(request):
    yield
    with open(os.environ["WHERE_FILE"], "a") as f:
        f.write(f"{request.node.name} {os.environ['PYTEST_XDIST_WORKER']}\\n")
"""

SUITE = """
import time

import pytest


@pytest.mark.realtime
@pytest.mark.parametrize("i", range(4))
def test_rig(i, where):
    time.sleep(0.2)


@pytest.mark.parametrize("i", range(6))
def test_other(i, where):
    time.sleep(0.1)
"""


def _run(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> pytest.RunResult:
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    monkeypatch.setenv("WHERE_FILE", str(pytester.path / "where.txt"))
    return pytester.runpytest_subprocess("-p", "no:cacheprovider", "-n", "2", "--dist", "loadgroup")


def test_the_realtime_tests_run_on_one_worker_and_the_rest_beside_them(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(test_suite=SUITE)
    res = _run(pytester, monkeypatch)
    res.assert_outcomes(passed=10)
    where = dict(line.split() for line in (pytester.path / "where.txt").read_text().splitlines())
    rigs = {w for name, w in where.items() if name.startswith("test_rig")}
    assert len(where) == 10 and len(rigs) == 1, where
    assert rigs < set(where.values())  # the other worker ran tests too


def test_a_test_id_two_tests_share_is_refused(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytester.makeconftest(
        CONFTEST
        + """

class Twice(pytest.Module):
    def collect(self):
        for _ in range(2):  # as schemathesis' parametrize did under pytest 9.2
            yield pytest.Function.from_parent(self, name="test_twice", callobj=lambda: None)


def pytest_pycollect_makemodule(module_path, parent):
    if module_path.name == "test_twice.py":
        return Twice.from_parent(parent, path=module_path)
"""
    )
    pytester.makepyfile(test_twice="", test_suite=SUITE)
    res = _run(pytester, monkeypatch)
    assert res.ret != 0
    assert "1 test ids are each shared by several tests" in res.stdout.str() + res.stderr.str()
    assert "test_twice.py::test_twice" in res.stdout.str() + res.stderr.str()


def test_a_session_that_never_ran_a_collected_test_fails_naming_it(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(test_suite=SUITE + "\n\ndef test_vanishes():\n    pass\n")
    res = _run(pytester, monkeypatch)
    out = res.stdout.str()
    assert res.ret == pytest.ExitCode.TESTS_FAILED, out
    assert "1 of 11 collected tests were never run: test_suite.py::test_vanishes" in out
