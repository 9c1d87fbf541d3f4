"""Fleet specs of every shape, hosted cores against the commands' own, the monitor's accounting (pure)."""

import pytest
from click.testing import CliRunner

from khepera import protocol as P
from khepera.tools.cli import fleet_host
from khepera.tools.cli import service_cmds
from khepera.tools.fleet.specs import SERVICES, SHAPES, fleet_specs, robot_specs
from khepera.tools.perf.fleet import FleetMonitor, holds, knee, next_size, summarise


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


# -- the second shape: several robots in one process ----------------------------------------------------------


def test_shared_shapes_host_every_robot_in_five_processes_or_one():
    per_kind = fleet_specs(8, shape="process-per-fleet-service", first=4)
    assert [s.command for s in per_kind] == ["fleet-host"] * 5 and len({s.name for s in per_kind}) == 5
    assert [s.args[s.args.index("--services") + 1] for s in per_kind] == list(SERVICES)
    assert all(s.args[:4] == ["--robots", "8", "--first", "4"] for s in per_kind)
    (one,) = fleet_specs(3, shape="process-per-fleet")
    assert one.args[one.args.index("--services") + 1] == ",".join(SERVICES)
    assert [s.args[-1] for s in fleet_specs(2, first=5) if s.command == "sim"] == ["k5", "k6"]
    with pytest.raises(ValueError):
        fleet_specs(2, shape="threads")
    assert len(SHAPES) == 3


def _core_of_command(monkeypatch, spec):
    """The core ``khepera <spec>`` would run (its ``serve`` replaced: no zenoh)."""
    got = {}
    monkeypatch.setattr(service_cmds, "serve", lambda core, zopts, config=None: got.update(core=core, robot=zopts.robot))
    result = CliRunner().invoke(getattr(service_cmds, spec.command), spec.args, standalone_mode=False)
    assert result.exception is None, result.output
    return got["core"], got["robot"]


@pytest.mark.parametrize("service", SERVICES)
def test_a_hosted_core_is_the_core_its_own_command_builds(monkeypatch, service):
    spec = next(s for s in robot_specs("k3", seed=3) if s.command == service)
    own, robot = _core_of_command(monkeypatch, spec)
    [(hosted_robot, hosted)] = [(r, c) for r, c in fleet_host.hosted_cores([service], 1, 3, "paper", 10.0)]
    assert (hosted_robot, type(hosted)) == (robot, type(own)) == ("k3", type(own))
    assert getattr(hosted, "config", None) == getattr(own, "config", None)
    if service == "goals":
        assert hosted.source() == own.source()
    if service == "sim":
        assert hosted.tick_period == own.tick_period == 0.1


def test_a_hosted_core_is_not_the_one_of_another_seed(monkeypatch):  # the control of the test above
    spec = next(s for s in robot_specs("k3", seed=3) if s.command == "learner")
    own, _ = _core_of_command(monkeypatch, spec)
    [(_, other)] = fleet_host.hosted_cores(["learner"], 1, 2, "paper", 10.0)
    assert other.config != own.config


def test_fleet_host_refuses_unknown_services_with_exit_code_2():
    result = CliRunner().invoke(fleet_host.command, ["--robots", "2", "--services", "sim,teleport"])
    assert result.exit_code == 2 and "teleport" in result.output


def _run(n, rate=10.0, p95=5.0, rss=100.0, running=True):
    return dict(robots=n, running=running, rate_min=rate, latency_p95_ms=p95, rss_mb_per_robot=rss)


def test_the_sweep_doubles_while_the_fleet_holds_then_looks_once_halfway():
    assert holds(_run(4)) and not holds(_run(4, rate=9.0)) and not holds(_run(4, p95=120.0))
    assert next_size([_run(16)]) == 32
    assert next_size([_run(16, rate=9.4)]) is None  # nothing held: nothing to refine
    assert next_size([_run(16), _run(32, rate=9.4)]) == 24
    assert next_size([_run(16), _run(32, rate=9.4), _run(24)]) is None
    assert next_size([_run(16), _run(32, rate=9.4), _run(24, p95=150.0)]) is None
    assert next_size([_run(256)]) is None  # the limit
    assert next_size([_run(16, rss=100.0)], mem_available_mb=6000) is None  # 32 x 100 MB > half of 6 GB
    assert next_size([_run(16, rss=100.0)], mem_available_mb=7000) == 32


def test_summary_counts_robot_processes_apart_from_routers_and_the_recorder():
    obs = {"running": True, "window_s": 10.0, "rates": [10.0, 9.0], "latency": [0.001] * 19 + [0.050],
           "seq_gaps": 0, "cpu": {"learner-k0-1": 0.2, "sim-k0-1": 0.1, "router-a": 0.5, "router": 0.1, "record": 0.3},
           "rss": {"learner-k0-1": 100.0, "sim-k0-1": 60.0, "router-a": 40.0, "router": 40.0, "record": 50.0}}
    r = summarise(2, obs, shape=SHAPES[1], hosts=2, cores=2, recorded_gaps=0)
    assert r["processes"] == 2 and r["cpu_per_robot"] == pytest.approx(0.15)
    assert r["router_cpu"] == pytest.approx(0.6) and r["rss_mb_per_robot"] == pytest.approx(80.0)
    assert r["rate_min"] == 9.0 and 1.0 < r["latency_p95_ms"] < 50.0


def test_the_report_tables_each_setup_from_the_perf_rows():
    from khepera.tools.fleet.report import setups, table
    from khepera.tools.perf.fleet import figure_rows

    run = dict(summarise(2, {"running": True, "window_s": 10.0, "rates": [9.8, 10.0], "latency": [0.004], "seq_gaps": 0,
                             "cpu": {"sim-k0": 0.1}, "rss": {"sim-k0": 60.0}}, shape=SHAPES[1], cores=2,
                             recorded_gaps=0))
    rows = figure_rows(run) + figure_rows(dict(run, robots=4, hosts=2, rate_min=7.0))
    rows.append({"figure": "fleet knee", "value": 2, "metric": "knee", "note": ""})
    assert list(setups(rows)) == [(SHAPES[1], 1, 2), (SHAPES[1], 2, 2)]
    text = table(rows)
    assert "| 2 | 9.80 | 4.0 | 0 / 0 | 5.0 | 30 |" in text and "| 4 | 7.00 |" in text and "fleet knee" in text
