"""The odometry integrator and core at the boundaries of their rules, and their counters (exact values).

Written against the mutants that survived test_odometry.py (docs/testing.md): each boundary (``<`` against
``<=``) is hit exactly, with a configuration whose metres per pulse is a power of two where a travel must equal
its bound, and every counter is checked after two events, not one.
"""

from __future__ import annotations

import logging

import pytest

from khepera.protocol import Odometry, ResetRequest
from khepera.services.node.core import FakeBus
from khepera.services.odometry import OdometryConfig, OdometryCore, OdometryIntegrator

from .test_odometry import M, enc

LOG = "khepera.services.odometry"


def test_a_reading_with_the_same_stamp_moves_without_a_speed():
    integ = OdometryIntegrator()
    integ.update(0, 0, 1.0)
    integ.update(10, 10, 1.5)  # moving: v > 0
    assert integ.update(20, 20, 1.5) == pytest.approx((20 * M, 0.0, 0.0, 0.0, 0.0))
    assert (integ.v, integ.omega, integ.resets) == (0.0, 0.0, 0)


def test_every_counter_counts_each_event():
    integ = OdometryIntegrator(OdometryConfig(max_stamp_gap=10.0))
    integ.update(5000, 5000, 0.0)
    for k in (1, 2):  # a counter reset each time: near zero after a big jump
        integ.update(5000, 5000, 10.0 * k)
        integ.update(0, 0, 10.0 * k + 0.25)
    assert integ.resets == 2
    t = 20.25  # the reference: (0, 0) at 20.25
    for k in (1, 2):  # an impossible jump, then a refused stamp gap, each twice
        assert integ.update(10**6 * k, 0, t + 0.25) is None  # 80 m in 0.25 s
        t += 10.75
        assert integ.update(10**6 * k, 0, t) is None  # 10.5 s after the last reading
    assert (integ.rejected_jumps, integ.refused_stamps) == (2, 2)


def test_a_stamp_gap_of_exactly_the_limit_is_integrated():
    integ = OdometryIntegrator(OdometryConfig(max_stamp_gap=60.0))
    integ.update(0, 0, 0.0)
    assert integ.update(100, 100, 60.0) == pytest.approx((100 * M, 0.0, 0.0, 100 * M / 60.0, 0.0))
    assert integ.update(200, 200, 120.25) is None and integ.refused_stamps == 1


def test_a_travel_of_exactly_the_bound_is_accepted():
    # 1/8 m per pulse, 1 m/s, no slack: 2 pulses in 0.25 s is exactly the bound, 3 pulses beyond it
    integ = OdometryIntegrator(OdometryConfig(mm_per_pulse=125.0, max_speed=1.0, jump_slack=0.0, wheel_base=1.0))
    assert integ.max_travel(0.25) == 0.25
    integ.update(10, 10, 0.0)
    assert integ.update(12, 12, 0.25) == (0.25, 0.0, 0.0, 1.0, 0.0)
    assert integ.update(15, 15, 0.5) is None and integ.rejected_jumps == 1


@pytest.mark.parametrize("left, right", [(256, 0), (0, -256), (-256, 256)])
def test_a_jump_to_counters_at_the_reset_band_is_a_reset(left, right):
    integ = OdometryIntegrator()
    integ.update(10_000, 10_000, 0.0)
    assert integ.update(left, right, 0.25) == (0.0, 0.0, 0.0, 0.0, 0.0) and integ.resets == 1


def test_one_counter_near_zero_is_no_reset():
    integ = OdometryIntegrator()
    integ.update(1000, 5000, 0.0)
    pose = integ.update(0, 5000, 0.25)  # the left wheel went back 1000 pulses (8 cm): a turn, not a reset
    assert integ.resets == 0 and pose is not None and pose[2] > 0.0


def test_a_jump_of_exactly_reset_jump_is_motion():
    integ = OdometryIntegrator()
    integ.update(512, 512, 0.0)
    assert integ.update(0, 0, 0.25) == pytest.approx((-512 * M, 0.0, 0.0, -512 * M / 0.25, 0.0))
    assert integ.resets == 0


def test_a_reset_stops_the_speeds_and_the_path_length_adds_every_step():
    integ = OdometryIntegrator()
    integ.update(5000, 5000, 0.0)
    integ.update(5100, 5100, 0.25)
    integ.update(5050, 5050, 0.5)  # back 50: path length adds its absolute value
    assert integ.path_length == pytest.approx(150 * M) and integ.v < 0.0
    integ.update(0, 0, 0.75)  # counter reset
    assert integ.pose()[3:] == (0.0, 0.0) and integ.path_length == pytest.approx(150 * M)


def test_core_counts_what_it_published_and_serves_a_reset_check():
    bus = FakeBus(OdometryCore(OdometryConfig(wall_lines=False)))
    for k in range(3):
        bus.send(enc(10 * k, 10 * k, 0.25 * k, k))
    bus.send(enc(10**8, 0, 1.0, 3))  # rejected: not published
    assert bus.call(ResetRequest(check=True)) == {"ok": True, "checked": True}
    bus.call(ResetRequest())
    bus.call(ResetRequest())
    assert bus.core.stats() == {"gaps": 0, "rejected_jumps": 1, "refused_stamps": 0, "resets": 0,
                                "origin_resets": 2, "published": 3}
    assert len(bus.of_type(Odometry)) == 3


def test_core_warnings_are_limited_by_the_message_time_and_say_what_happened(caplog):
    bus = FakeBus(OdometryCore(OdometryConfig(warn_interval=5.0)))
    with caplog.at_level(logging.WARNING, logger=LOG):
        bus.send(enc(0, 0, 0.0, 0), now=100.0)
        bus.send(enc(10**8, 0, 0.25, 1), now=100.25)  # rejected jump
        bus.send(enc(2 * 10**8, 0, 0.5, 5), now=110.0)  # a gap 1 -> 5, and a jump again: rejected
        bus.send(enc(0, 0, 0.75, 9), now=120.0)  # gap 5 -> 9
    assert [r.getMessage() for r in caplog.records] == [
        "odometry: impossible encoder jump or stamp gap at stamp 0.250 rejected",
        "odometry: encoder seq gap 1 -> 5",
        "odometry: impossible encoder jump or stamp gap at stamp 0.500 rejected",
        "odometry: encoder seq gap 5 -> 9",
    ]
