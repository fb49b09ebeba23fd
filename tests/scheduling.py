"""How ``make test`` shares its two xdist workers, and a guard that no collected test goes unrun.

``pytest -n 2 --dist loadgroup``: every ``realtime`` test (a whole rig as processes at real time)
is put in one xdist group, so they run one after the other on one worker while the other worker
runs the rest; none waits on ``tests/conftest.py``'s lock for the other's rig.

Under ``--dist loadgroup`` xdist keys its work by test id, so tests that share one are run once:
under pytest 9.2 schemathesis' own parametrize gave its 35 API operations one id, and a
fresh-clone run passed 832 of 866 collected tests and exited 0
(``tests/server/test_schemathesis.py`` now parametrizes them itself). So a collection in which
two tests share an id is an error, naming it, and a session whose workers collected a test it
never reported fails, naming it.
"""

from __future__ import annotations

import collections

import pytest

REALTIME_GROUP = "realtime"


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Before xdist reads the ids and groups: every id one test's, the realtime tests grouped."""
    shared = [i for i, n in collections.Counter(item.nodeid for item in items).items() if n > 1]
    if shared:
        raise pytest.UsageError(
            f"{len(shared)} test ids are each shared by several tests, which xdist would run "
            "once: " + ", ".join(shared[:5])
        )
    for item in items:
        if item.get_closest_marker("realtime") is not None:
            item.add_marker(pytest.mark.xdist_group(REALTIME_GROUP))


class _RanEveryTest:
    """On the xdist controller: the ids the workers collected, against those reported."""

    def __init__(self) -> None:
        self.collected: set[str] = set()
        self.reported: set[str] = set()

    @pytest.hookimpl(optionalhook=True)
    def pytest_xdist_node_collection_finished(self, node: object, ids: list[str]) -> None:
        self.collected.update(ids)

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        self.reported.add(report.nodeid)

    @pytest.hookimpl(trylast=True)
    def pytest_sessionfinish(self, session: pytest.Session, exitstatus: int) -> None:
        unrun = sorted(self.collected - self.reported)
        if unrun and exitstatus == pytest.ExitCode.OK:
            reporter = session.config.pluginmanager.get_plugin("terminalreporter")
            if reporter is not None:
                reporter.write_line(
                    f"{len(unrun)} of {len(self.collected)} collected tests were never run: "
                    + ", ".join(unrun[:5]),
                    red=True,
                )
            session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_configure(config: pytest.Config) -> None:
    if not hasattr(config, "workerinput"):  # the controller (or a run without xdist)
        config.pluginmanager.register(_RanEveryTest(), "jumbo-ran-every-test")
