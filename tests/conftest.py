"""Session-wide hooks."""

from tests import reliability


def pytest_sessionfinish(session, exitstatus):
    reliability.flush()
