"""Suite-wide test policy.

Tests that run an emulator in the test's own process share its GIL and its scheduling with the driver under test.
On a loaded 2-core CI machine the whole process was seen to stall for ~50 ms now and then, which these tests can
mistake for a lost reply (a retry more than counted, a bring-up ping timing out). They are rerun up to twice: a
real fault fails every run, while a scheduling hiccup does not repeat. Timing itself is measured by ``make bench``,
never asserted here.
"""

from __future__ import annotations

import pytest

TIMING_COUPLED = frozenset(
    {
        "test_dxl_bus.py",
        "test_dxl_port.py",
        "test_dxl_receive_fuzz.py",
        "test_fake_xm430.py",
        "test_fake_mti.py",
        "test_mti_driver.py",
        "test_mti_cli.py",
        "test_probe_motors.py",
        "test_demo.py",
        "test_sim_bridge.py",
        "test_daemon_run.py",
        "test_record.py",
        "test_sub.py",
    }
)
RERUNS = 2


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in TIMING_COUPLED:
            item.add_marker(pytest.mark.flaky(reruns=RERUNS, reruns_delay=0.2))
