"""The pure side of topics / hz / bw / show / echo: rates, formatting, field paths, lookups, completion;
and ``key_matches`` against zenoh's own key-expression matching."""

from __future__ import annotations

import itertools

import pytest
import zenoh
from click.testing import CliRunner

from khepera import protocol as P
from khepera.tools.cli import topic_stats as T
from khepera.tools.cli.cli import cli
from khepera.tools.cli.inspect_cmds import complete_key, complete_name, topic_table
from khepera.tools.record.reader import key_matches


@pytest.mark.parametrize("value, text", [(142.70000000000002, "142.7"), (0.1 + 0.2, "0.3"), (1765432100.1234567,
                                         "1765432100.123457"), (3.0, "3.0"), (0.0, "0.0"), (-2.5e-7, "-2.5e-07"),
                                         (0.123456789, "0.123457")])
def test_floats_print_at_a_readable_precision(value, text):
    assert T.fmt_float(value) == text


def test_a_line_names_the_key_and_rounds_floats():
    data = P.to_dict(P.Odometry(stamp=142.70000000000002, x=0.1 + 0.2, y=0.0, theta=0.0, v=0.0, omega=0.0))
    assert T.line("khepera/k1/odometry", data) == "khepera/k1/odometry: stamp=142.7 seq=0 x=0.3 y=0.0 theta=0.0 " \
                                                  "v=0.0 omega=0.0"
    assert str(P.Odometry(stamp=142.70000000000002, x=0, y=0, theta=0, v=0, omega=0)).count("142.70000000000002")


def test_field_paths_go_through_maps_and_arrays():
    data = {"values": [1, 2, 3], "counters": {"keys": {"a": {"received": 4}}}}
    assert T.get_field(data, "values.2") == 3 and T.get_field(data, "values.-1") == 3
    assert T.get_field(data, "counters.keys.a.received") == 4
    for bad in ("values.3", "nosuch", "values.x", "counters.keys.b"):
        with pytest.raises(KeyError):
            T.get_field(data, bad)


def test_rate_meter_gives_rate_and_period_spread():
    m = T.RateMeter(window=100)
    for i, t in enumerate([0.0, 0.1, 0.2, 0.35, 0.45]):
        m.add(t, 40 + i)
    assert m.rate() == pytest.approx(4 / 0.45)
    line = m.hz_line()
    assert "average rate: 8.889 Hz" in line and "min: 0.1000 s" in line and "max: 0.1500 s" in line
    assert "window: 5" in line
    assert "mean: 42 B" in m.bw_line() and "min: 40 B" in m.bw_line() and "max: 44 B" in m.bw_line()
    assert "no rate yet" in T.RateMeter().hz_line()


def test_rate_meter_keeps_only_its_window():
    m = T.RateMeter(window=3)
    for t in (0.0, 10.0, 10.1, 10.2):
        m.add(t, 1)
    assert m.count == 4 and m.periods() == pytest.approx([0.1, 0.1])


def _stats(stamp, published, received=0):
    keys = {"khepera/k1/odometry": {"published": published}, "khepera/k1/sensors/encoders": {"received": received}}
    return P.Stats(stamp=stamp, service="odometry", counters={"pid": 7, "host": "h", "keys": keys, "resets": 0,
                                                               "phase": "learn"})


def test_service_line_has_rates_from_two_stats_and_the_state():
    line = T.service_line(_stats(10.0, 100, 100), _stats(12.0, 140, 140))
    assert "out: odometry 20.0/s" in line and "in: sensors/encoders 20.0/s" in line
    assert "state: resets=0 phase='learn'" in line and "pid 7@h" in line
    assert "odometry ?/s" in T.service_line(None, _stats(12.0, 140))  # one stats: no rate yet


def test_topic_table_names_publishers_and_subscribers_from_stats():
    m = T.RateMeter()
    for t in (0.0, 0.05, 0.1, 0.15):
        m.add(t, 60)
    rows = topic_table({"khepera/k1/odometry": m}, {"khepera/k1/odometry": "khepera.Odometry/1"},
                       {"odometry": _stats(1.0, 5, 5)}, span=1.0)
    assert rows[0].split() == ["KEY", "SCHEMA", "RATE", "PUBLISHERS", "SUBSCRIBERS"]
    odo = next(r for r in rows if r.startswith("khepera/k1/odometry"))
    assert odo.split() == ["khepera/k1/odometry", "khepera.Odometry/1", "20.0", "Hz", "odometry", "-"]
    enc = next(r for r in rows if "encoders" in r)  # counted by a reader, not seen: no publisher known
    assert enc.split() == ["khepera/k1/sensors/encoders", "khepera.Encoders/1", "0", "Hz", "?", "odometry"]


def test_lookup_finds_topics_services_and_schemas():
    assert T.lookup("odometry") == [P.Odometry]
    assert T.lookup("goal") == [P.Goal, P.GoalRequest]  # the topic and the service
    assert T.lookup("srv/goal") == [P.GoalRequest] and T.lookup("khepera/k1/stats/sim") == [P.Stats]
    assert T.lookup("khepera.Proximity/1") == [P.Proximity] and T.lookup("nosuch") == []


def test_show_prints_fields_with_type_unit_range_and_meaning():
    out = CliRunner().invoke(cli, ["show", "sensors/proximity"])
    assert out.exit_code == 0, out.output
    row = next(r for r in out.stdout.splitlines() if r.strip().startswith("values"))
    assert "array[8] of int" in row and "Khepera IR units" in row and "0 .. 1023" in row and "front-left" in row
    out = CliRunner().invoke(cli, ["show", "nosuch"])
    assert out.exit_code == 2 and "odometry" in out.output and "reset" in out.output  # lists the valid names


def test_completion_of_keys_and_services():
    assert complete_key(None, None, "sens") == ["sensors/proximity", "sensors/encoders", "sensors/**"]
    assert "stats/*" in complete_key(None, None, "st")
    assert complete_name(None, None, "res") == ["reset"]


def test_completion_through_click(monkeypatch):
    monkeypatch.setenv("COMP_WORDS", "khepera echo sen")
    monkeypatch.setenv("COMP_CWORD", "2")
    monkeypatch.setenv("_KHEPERA_COMPLETE", "bash_complete")
    out = CliRunner().invoke(cli, [], prog_name="khepera", env={"_KHEPERA_COMPLETE": "bash_complete"})
    assert "sensors/proximity" in out.output, out.output


PATTERNS = ["khepera/k1/odometry", "khepera/*/odometry", "khepera/k1/*", "khepera/k1/**", "khepera/**", "**",
            "khepera/**/pose", "*/k1/sensors/*", "khepera/k1/sensors/**", "khepera/*/stats/*", "**/encoders"]
KEYS = ["khepera/k1/odometry", "khepera/k2/odometry", "khepera/k1/sensors/proximity", "khepera/k1/sensors/encoders",
        "khepera/k1/sim/pose", "khepera/k1/stats/sim", "khepera/k1", "khepera", "other/k1/odometry"]


@pytest.mark.parametrize("pattern, key", list(itertools.product(PATTERNS, KEYS)))
def test_key_matches_agrees_with_zenoh(pattern, key):
    assert key_matches(pattern, key) is zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key))
    assert key_matches(pattern, key) is zenoh.KeyExpr(pattern).includes(zenoh.KeyExpr(key))
