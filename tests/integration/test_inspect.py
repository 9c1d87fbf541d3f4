"""topics / hz / bw / echo wildcards / ps --stats against a real simulator and odometry on loopback zenoh."""

from __future__ import annotations

import re
import time

import pytest

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from tests.integration.conftest import wait_until

pytestmark = pytest.mark.integration


@pytest.fixture
def stack(spawn, zopts):
    spawn("sim", "--realtime", "--rate", "20")
    spawn("odometry")
    with Bus(zopts) as bus:
        assert wait_until(lambda: len(bus.alive_services(timeout=0.5)) == 2, 30.0)
    return spawn


def test_topics_lists_keys_with_schema_rate_publishers_and_subscribers(stack):
    code, out = stack("topics", "--duration", "2.5").wait(timeout=30)
    assert code == 0, out
    rows = {r.split()[0]: r.split() for r in out.splitlines() if r.startswith("khepera/")}
    assert rows["khepera/k1/odometry"][1] == "khepera.Odometry/1" and rows["khepera/k1/odometry"][4] == "odometry"
    enc = rows["khepera/k1/sensors/encoders"]
    assert enc[1] == "khepera.Encoders/1" and enc[4] == "sim" and enc[5] == "odometry"
    assert float(enc[2]) > 0 and "services alive: k1/odometry, k1/sim" in out


def test_hz_agrees_with_a_count_taken_in_the_same_run(stack, zopts):
    times: list[float] = []
    with Bus(zopts) as bus:
        bus.subscribe(P.Odometry, lambda m, k: times.append(time.monotonic()))
        code, out = stack("hz", "odometry", "--duration", "4", "--window", "1000").wait(timeout=40)
    assert code == 0, out
    last = [r for r in out.splitlines() if r.startswith("khepera/k1/odometry: average rate")][-1]
    rate, lo, hi = (float(v) for v in re.search(r"rate: ([\d.]+) Hz +min: ([\d.]+) s +max: ([\d.]+) s", last).groups())
    control = (len(times) - 1) / (times[-1] - times[0])  # the same stream, counted here
    assert abs(rate - control) < 0.25 * control and lo <= 1 / rate <= hi, (last, control)


def test_bw_reports_the_encoded_size(stack):
    code, out = stack("bw", "sensors/proximity", "--duration", "2").wait(timeout=30)
    assert code == 0, out
    mean = float(re.findall(r"mean: (\d+) B", out)[-1])
    size = len(P.encode(P.Proximity(stamp=12.35, seq=123, values=(1000,) * 8)))  # the largest a reading can be
    assert 0.6 * size < mean <= size, (out, size)


def test_echo_takes_wildcards_prints_keys_and_picks_fields(stack):
    code, out = stack("echo", "sensors/**", "--count", "6").wait(timeout=30)
    assert code == 0, out
    keys = {line.split(":")[0] for line in out.splitlines() if line.startswith("khepera/")}
    assert keys == {"khepera/k1/sensors/proximity", "khepera/k1/sensors/encoders"}, out
    assert not re.search(r"\d\.\d{7,}", out), out  # no 142.70000000000002
    code, out = stack("echo", "sensors/proximity", "--field", "values.2", "--field", "stamp", "-n", "2").wait(30)
    assert code == 0 and len(re.findall(r"^khepera/k1/sensors/proximity: values\.2=\d+ stamp=[\d.]+$", out, re.M)) == 2
    code, out = stack("echo", "**", "--count", "30", "--json").wait(timeout=30)
    assert code == 0 and '"key": "khepera/k1/odometry"' in out and '"key": "khepera/k1/sensors/' in out, out


def test_ps_stats_shows_rates_and_state(stack):
    code, out = stack("ps", "--stats").wait(timeout=30)
    assert code == 0, out
    odo = next(r for r in out.splitlines() if "\todometry\t" in r)
    rate = float(re.search(r"out: odometry ([\d.]+)/s", odo).group(1))
    assert rate > 0 and "in: sensors/encoders" in odo and "state: " in odo and "resets=" in odo, odo


def test_echo_of_a_key_with_nothing_on_it_times_out(stack):
    code, out = stack("echo", "episode", "--timeout", "1").wait(timeout=30)
    assert code == 1 and "no message on khepera/k1/episode" in out


def test_unknown_keys_are_usage_errors_listing_the_valid_ones(stack):
    for argv in (["echo", "nosuch"], ["hz", "nosuch"], ["bw", "sensors/nosuch"], ["pub", "nosuch", "{}"]):
        code, out = stack(*argv).wait(timeout=30)
        assert code == 2 and "known keys: sensors/proximity" in out and "odometry" in out, (argv, out)


