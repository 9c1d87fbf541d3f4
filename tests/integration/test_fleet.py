"""A fleet of four simulated robots on one router, in both process shapes: every loop closes, nothing is
lost, one recorder keeps up; and a fleet split over two hosts (namespaces) when they can be made."""

import pytest

from khepera.tools.fleet.specs import SERVICES, SHAPES
from khepera.tools.record.info import info
from khepera.tools.perf.fleet import RATE, run_fleet, run_two_hosts

pytestmark = pytest.mark.integration


def _assert_closed_and_lossless(r: dict) -> None:
    assert r["running"], "not every robot's learner answered its sensors within the start timeout"
    # every robot's loop is closed: its learner answers the sim's 10 Hz observations (half the rate is the
    # floor on a loaded CI machine; the achieved figure is what `khepera perf --only fleet` reports)
    assert r["rate_min"] >= RATE / 2, r
    assert r["seq_gaps"] == 0, r
    assert r["recorded_gaps"] == 0, r


def test_four_robots_on_one_router_lose_nothing(tmp_path):
    r = run_fleet(4, window=5.0, record_to=str(tmp_path / "fleet.mcap"))
    _assert_closed_and_lossless(r)
    assert r["processes"] == 20


def test_four_robots_hosted_five_to_a_process_lose_nothing_and_report_per_robot(tmp_path):
    path = str(tmp_path / "fleet.mcap")
    r = run_fleet(4, window=5.0, record_to=path, shape=SHAPES[1])
    _assert_closed_and_lossless(r)
    assert r["processes"] == 5
    # each hosted core keeps the runner's contract under its own robot: stats of every service of every robot
    topics = {c["topic"] for c in info(path)["channels"]}
    missing = {f"khepera/k{i}/stats/{s}" for i in range(4) for s in SERVICES} - topics
    assert not missing, sorted(missing)


@pytest.mark.netns
def test_two_robots_on_two_hosts_lose_nothing_across_the_routers(tmp_path):
    from khepera.tools.fleet.netns import unavailable_reason

    reason = unavailable_reason()
    if reason:
        pytest.skip(f"network namespaces unavailable: {reason}")
    r = run_two_hosts(2, window=5.0, record_to=str(tmp_path / "fleet.mcap"), shape=SHAPES[1])
    _assert_closed_and_lossless(r)  # k1 runs on host b: its loop and its recording cross the router link
    assert r["hosts"] == 2
