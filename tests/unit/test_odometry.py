import logging
import math

import pytest

from khepera.protocol import Encoders, Odometry, ResetRequest, validate
from khepera.services.node.core import FakeBus
from khepera.services.odometry import (
    OdometryConfig, OdometryCore, OdometryIntegrator, arc_step, counter_delta, wrap_angle,
)

CFG = OdometryConfig()
M = CFG.mm_per_pulse / 1000.0  # [m / pulse]
DT = 0.1  # [s]


def drive(integ, speeds, steps, start=(0, 0), t0=0.0, dt=DT):
    """Feed constant wheel speeds [pulses / step]; returns the last pose."""
    left, right = start
    integ.update(left, right, t0)
    pose = None
    for k in range(1, steps + 1):
        left, right = left + speeds[0], right + speeds[1]
        pose = integ.update(left, right, t0 + k * dt)
    return pose


def test_first_reading_sets_reference():
    integ = OdometryIntegrator()
    assert integ.update(12345, -678, 3.0) == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert integ.update(12345, -678, 3.1) == (0.0, 0.0, 0.0, 0.0, 0.0)


def test_straight_line():
    x, y, theta, v, omega = drive(OdometryIntegrator(), (100, 100), 10)
    assert x == pytest.approx(1000 * M)
    assert y == pytest.approx(0.0, abs=1e-12)
    assert theta == pytest.approx(0.0, abs=1e-12)
    assert v == pytest.approx(100 * M / DT)
    assert omega == pytest.approx(0.0, abs=1e-12)


def test_spin_in_place():
    n, d = 20, 50
    x, y, theta, v, omega = drive(OdometryIntegrator(), (-d, d), n)
    assert (x, y) == (pytest.approx(0.0, abs=1e-12), pytest.approx(0.0, abs=1e-12))
    assert theta == pytest.approx(wrap_angle(n * 2 * d * M / CFG.wheel_base))
    assert v == pytest.approx(0.0, abs=1e-12)
    assert omega == pytest.approx(2 * d * M / CFG.wheel_base / DT)


def test_arc_matches_closed_form():
    dl, dr, n = 40, 60, 25
    pose = drive(OdometryIntegrator(), (dl, dr), n)
    ds, dth = 0.5 * (dl + dr) * M * n, (dr - dl) * M / CFG.wheel_base * n
    radius = ds / dth
    assert pose[0] == pytest.approx(radius * math.sin(dth))
    assert pose[1] == pytest.approx(radius * (1 - math.cos(dth)))
    assert pose[2] == pytest.approx(dth)


def test_theta_stays_wrapped():
    integ = OdometryIntegrator()
    drive(integ, (-60, 60), 200)
    assert -math.pi <= integ.theta <= math.pi


def test_arc_step_small_turn_is_continuous():
    a = arc_step(0.0, 0.0, 0.3, 0.01, 1e-12)
    b = arc_step(0.0, 0.0, 0.3, 0.01, 0.0)
    assert a == pytest.approx(b)


def test_wrap_at_2_31():
    assert counter_delta(-(2**31) + 5, 2**31 - 5) == 10
    assert counter_delta(2**31 - 5, -(2**31) + 5) == -10
    x, *_ = drive(OdometryIntegrator(), (100, 100), 10, start=(2**31 - 350, 2**31 - 350))
    assert x == pytest.approx(1000 * M)


def test_counter_reset_rereferences_without_moving():
    integ = OdometryIntegrator()
    before = drive(integ, (100, 100), 30)  # counters at 3000
    assert integ.update(0, 0, 3.1)[:3] == before[:3]
    assert integ.resets == 1
    assert integ.update(100, 100, 3.2)[0] == pytest.approx(before[0] + 100 * M)


def test_driving_back_through_zero_is_not_a_reset():
    integ = OdometryIntegrator()
    x, *_ = drive(integ, (-100, -100), 10, start=(500, 500))
    assert x == pytest.approx(-1000 * M)
    assert integ.resets == 0


def test_impossible_jump_rejected_then_rereferenced():
    integ = OdometryIntegrator()
    before = drive(integ, (100, 100), 10)
    assert integ.update(1000 + 200_000, 1000 + 200_000, 1.1) is None  # 16 m in 0.1 s
    assert integ.rejected_jumps == 1
    after = integ.update(201_100, 201_100, 1.2)
    assert after[0] == pytest.approx(before[0] + 100 * M)


def test_long_gap_with_plausible_motion_integrates():
    integ = OdometryIntegrator()
    integ.update(0, 0, 0.0)
    x, *_ = integ.update(5000, 5000, 10.0)  # 0.4 m in 10 s
    assert x == pytest.approx(5000 * M)


def enc(left, right, stamp, seq):
    return Encoders(stamp=stamp, seq=seq, left=left, right=right)


def test_core_publishes_with_encoder_stamp():
    bus = FakeBus(OdometryCore())
    for k in range(5):
        bus.send(enc(100 * k, 100 * k, 2.0 + k * DT, k), now=99.0)
    odos = bus.of_type(Odometry)
    assert [o.stamp for o in odos] == [pytest.approx(2.0 + k * DT) for k in range(5)]
    assert odos[-1].x == pytest.approx(400 * M)
    for o in odos:
        validate(o)


def test_core_counts_seq_gap_and_warns_once(caplog):
    bus = FakeBus(OdometryCore())
    with caplog.at_level(logging.WARNING, logger="khepera.services.odometry"):
        bus.send(enc(0, 0, 0.0, 0), now=0.0)
        bus.send(enc(100, 100, 0.1, 1), now=0.1)
        bus.send(enc(400, 400, 0.4, 4), now=0.4)  # lost 2, 3: a bigger delta
        bus.send(enc(500, 500, 0.5, 5), now=0.5)
        bus.send(enc(700, 700, 0.7, 7), now=0.7)  # second gap within the warn interval
    assert bus.core.stats()["gaps"] == 2
    assert len([r for r in caplog.records if "gap" in r.getMessage()]) == 1
    assert bus.of_type(Odometry)[-1].x == pytest.approx(700 * M)


def test_core_rejects_garbage_across_gap():
    bus = FakeBus(OdometryCore())
    bus.send(enc(0, 0, 0.0, 0))
    assert bus.send(enc(10**8, -(10**8), 0.2, 2)) == []
    stats = bus.core.stats()
    assert (stats["gaps"], stats["rejected_jumps"]) == (1, 1)


def test_core_reset_request_moves_origin():
    bus = FakeBus(OdometryCore())
    for k in range(5):
        bus.send(enc(100 * k, 100 * k, k * DT, k))
    reply = bus.call(ResetRequest())
    assert reply["ok"] and reply["previous"][0] == pytest.approx(400 * M)
    first = bus.send(enc(500, 500, 0.5, 5))[0]
    assert (first.x, first.y, first.theta) == (0.0, 0.0, 0.0)
    second = bus.send(enc(600, 600, 0.6, 6))[0]
    assert second.x == pytest.approx(100 * M)
    assert bus.core.stats()["origin_resets"] == 1


def test_stamp_going_back_rereferences():
    integ = OdometryIntegrator()
    before = drive(integ, (20, 20), 5)  # counters at 100, well inside the reset band
    assert integ.update(30, 30, 0.0)[:3] == before[:3]
    assert integ.resets == 1
    assert integ.update(50, 50, 0.1)[0] == pytest.approx(before[0] + 20 * M)


def test_a_far_future_stamp_buys_no_jump():
    """Encoders{stamp: now + 1e9, left = right = 1e9} was accepted as an 80 km step."""
    bus = FakeBus(OdometryCore())
    bus.send(enc(0, 0, 100.0, 0))
    assert bus.send(enc(10**9, 10**9, 100.0 + 1e9, 1)) == []
    stats = bus.core.stats()
    assert stats["refused_stamps"] == 1 and stats["rejected_jumps"] == 0
    back = bus.send(enc(10**9 + 80, 10**9 + 80, 100.1, 2))  # the real clock again: re-referenced, no motion
    assert len(back) == 1 and (back[0].x, back[0].y) == (0.0, 0.0)
    assert bus.core.integrator.path_length == 0.0


@pytest.mark.parametrize("dt", [1.5, 5.0, 59.0])
def test_travel_bound_is_top_speed_over_a_capped_gap(dt):
    integ = OdometryIntegrator()
    cap = CFG.max_speed * CFG.max_gap + CFG.jump_slack  # [m] 1.02 m
    integ.update(0, 0, 0.0)
    assert integ.update(int(1.1 * cap / M), int(1.1 * cap / M), dt) is None  # 10 % beyond the cap
    assert integ.rejected_jumps == 1
    integ.update(0, 0, 0.0)  # stamp back: re-referenced
    assert integ.update(int(0.9 * cap / M), int(0.9 * cap / M), dt) is not None  # within it: integrated
    assert integ.max_travel(0.1) == pytest.approx(CFG.max_speed * 0.1 + CFG.jump_slack)


def test_stamp_gap_beyond_the_limit_is_refused_then_rereferenced():
    integ = OdometryIntegrator()
    integ.update(0, 0, 0.0)
    assert integ.update(10, 10, CFG.max_stamp_gap + 1.0) is None
    assert integ.refused_stamps == 1
    assert integ.update(110, 110, CFG.max_stamp_gap + 1.1)[0] == pytest.approx(100 * M)
