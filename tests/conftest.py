"""Session-wide hooks."""

from tests import reliability


def pytest_sessionfinish(session, exitstatus):
    reliability.flush(session, exitstatus)  # under .test-artifacts/ (ignored), never into docs/
