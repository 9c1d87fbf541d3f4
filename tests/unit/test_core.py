import logging

from khepera.services.node.core import LogLimiter


def test_log_limiter_one_line_per_period_and_counts_the_rest(caplog):
    lim = LogLimiter(5.0)
    log = logging.getLogger("t")
    with caplog.at_level(logging.WARNING):
        for now in (0.0, 1.0, 2.0, 6.0, 6.5):
            lim.warn(log, "gap", now, "gap at %.1f", now)
    assert [r.getMessage() for r in caplog.records] == ["gap at 0.0", "gap at 6.0 (+2 more)"]
    assert lim.ok("other", 6.5) and not lim.ok("other", 7.0)
