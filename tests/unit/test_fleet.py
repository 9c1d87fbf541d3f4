"""Fleet specs and the fleet monitor's accounting (pure)."""

import pytest

from khepera import protocol as P
from khepera.tools.fleet import fleet_specs
from khepera.tools.perf_fleet import FleetMonitor, knee


def test_specs_name_every_robot_and_service_apart():
    specs = fleet_specs(3)
    assert len(specs) == 15 and len({s.name for s in specs}) == 15
    sims = [s for s in specs if s.command == "sim"]
    assert [s.args[-1] for s in sims] == ["k0", "k1", "k2"]
    assert all("--realtime" in s.args for s in sims)
    with pytest.raises(ValueError):
        fleet_specs(0)


def _put(mon, key, t, **fields):
    cls = P.Proximity if key.endswith("proximity") else P.WheelCommand
    mon.on_sample(key, P.encode(cls(**fields)), "", int(t * 1e9))


def test_monitor_pairs_commands_with_sensors_and_counts_gaps():
    mon = FleetMonitor()
    for seq in (0, 1, 2, 5):  # 3 and 4 lost
        _put(mon, "khepera/k0/sensors/proximity", 10.0 + seq, stamp=float(seq), seq=seq, values=(0,) * 8)
        _put(mon, "khepera/k0/cmd/wheels", 10.002 + seq, stamp=float(seq), seq=seq, left=1, right=1,
             source="learner")
    _put(mon, "khepera/k1/cmd/wheels", 1.0, stamp=0.0, seq=0, left=0, right=0, source="a")
    _put(mon, "khepera/k1/cmd/wheels", 1.1, stamp=0.1, seq=0, left=0, right=0, source="b")  # another source
    assert mon.gaps == {"k0": 4}
    assert len(mon.latency["k0"]) == 4 and all(abs(v - 0.002) < 1e-6 for v in mon.latency["k0"])
    assert "k1" not in mon.latency  # no sensor with that stamp: no latency, no crash
    mon.on_sample("khepera/k0/cmd/wheels", b"\xc1junk", "", 0)  # junk is ignored
    assert len(mon.commands["k0"]) == 4


def test_knee_is_the_largest_size_that_keeps_rate_and_latency():
    row = dict(running=True, rate_min=10.0, latency_p95_ms=5.0)
    rows = [dict(row, robots=1), dict(row, robots=2), dict(row, robots=4, rate_min=8.0), dict(row, robots=8)]
    assert knee(rows) == 8
    rows[-1]["latency_p95_ms"] = 150.0
    assert knee(rows) == 2
