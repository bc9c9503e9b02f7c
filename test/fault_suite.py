"""Pytest plugin of the fault-injection suite (test/faults): every test there is one kind of fault,
marked with its area.

Loaded by test/conftest.py (``pytest_plugins``); a second ``conftest.py`` in test/faults would
shadow the root one's module name (the tests import fixtures helpers ``from conftest``).

Mark a test (or a ``pytest.param``) ``@pytest.mark.fault("area", "kind")``;
mark the slow ones (processes killed and restarted, disk full, floods) also
``@pytest.mark.slow_fault``. ``make test`` runs the fast kinds; ``make faults``
(``pytest test/faults --all-faults``) runs every kind and prints a table of
kinds tried / handled per area. Each kind asserts what the standards ask: a
clear reason naming the field, the process alive, the last good state kept,
limits never exceeded, nothing recorded lost.
"""

from __future__ import annotations

import collections

import pytest


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "fault(area, kind): one kind of fault of the fault-injection suite"
    )
    config.addinivalue_line("markers", "slow_fault: a slow fault kind, run by make faults only")
    config._fault_outcomes = {}


def pytest_collection_modifyitems(config, items):
    if config.getoption("--all-faults"):
        return
    skip = pytest.mark.skip(reason="slow fault kind: make faults runs it")
    for item in items:
        if item.get_closest_marker("slow_fault"):
            item.add_marker(skip)


def _kind(item) -> tuple[str, str] | None:
    marker = item.get_closest_marker("fault")
    if marker is None:
        return None
    area, kind = marker.args[:2]
    return area, kind


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    key = _kind(item)
    if key is None:
        return
    outcomes = item.config._fault_outcomes
    if report.when == "call":
        outcomes[key] = "handled" if report.passed else "failed"
    elif report.when == "setup" and report.skipped:
        outcomes.setdefault(key, "skipped")
    elif report.failed:
        outcomes[key] = "failed"


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    outcomes = config._fault_outcomes
    if not outcomes:
        return
    table = collections.defaultdict(collections.Counter)
    for (area, _), result in outcomes.items():
        table[area][result] += 1
    write = terminalreporter.write_line
    write("")
    write("fault-injection suite: kinds tried / handled per area")
    write(f"{'area':<22}{'tried':>7}{'handled':>9}{'failed':>8}{'skipped':>9}")
    total = collections.Counter()
    for area in sorted(table):
        c = table[area]
        tried = c["handled"] + c["failed"]
        total.update(c)
        write(f"{area:<22}{tried:>7}{c['handled']:>9}{c['failed']:>8}{c['skipped']:>9}")
    write(
        f"{'all':<22}{total['handled'] + total['failed']:>7}{total['handled']:>9}"
        f"{total['failed']:>8}"
        f"{total['skipped']:>9}"
    )
    for (area, kind), result in sorted(outcomes.items()):
        if result == "failed":
            write(f"  not handled: {area}: {kind}")
