"""A fleet of four simulated robots on one router: every loop closes, nothing is lost, one recorder keeps up."""

import pytest

from khepera.tools.perf_fleet import RATE, run_fleet

pytestmark = pytest.mark.integration


def test_four_robots_on_one_router_lose_nothing(tmp_path):
    r = run_fleet(4, window=5.0, record_to=str(tmp_path / "fleet.mcap"))
    assert r["running"], "not every robot's learner answered its sensors within the start timeout"
    # every robot's loop is closed: its learner answers the sim's 10 Hz observations (half the rate is the
    # floor on a loaded CI machine; the achieved figure is what `khepera perf --only fleet` reports)
    assert r["rate_min"] >= RATE / 2, r
    assert r["seq_gaps"] == 0, r
    assert r["recorded_gaps"] == 0, r
