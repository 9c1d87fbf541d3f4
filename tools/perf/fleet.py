"""``khepera perf --only fleet``: N simulated robots on one zenoh network, each at 10 Hz real time.

For N = 1, 2, 4, 8, 16 robots (``--robots`` lists them), every robot's five
services run as their own processes through one embedded router
(``tools/fleet/specs.py``). A monitor session on the same router hears every
robot's ``sensors/proximity`` and ``cmd/wheels`` and measures, over a window
after all robots run:

- the achieved command rate per robot (the sim publishes at 10 Hz; the
  learner answers each observation), against the 10 Hz asked for;
- the sensor-to-command latency: receive time of a ``cmd/wheels`` minus the
  receive time of the ``sensors/proximity`` with the same stamp (the learner
  stamps its command with the observation's stamp), both on the monitor's
  clock; 95th percentile;
- sequence gaps on the robots' keys (per publisher and source);
- CPU (user + system, from ``/proc/<pid>/stat``) and resident memory of the
  services, per robot; the router's CPU on its own.

The knee is the largest N whose robots still reach 95 % of the asked rate
with a p95 latency under one control period.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from contextlib import contextmanager

import numpy as np

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from khepera.services.node.zconfig import ZenohOptions, free_port
from khepera.tools.fleet.specs import SHAPES, fleet_specs, robot_names
from khepera.tools.launcher import Launcher, ServiceSpec

log = logging.getLogger("khepera.perf_fleet")

RATE = 10.0  # [Hz] asked of every robot
GAP_KEYS = ("sensors/proximity", "sensors/encoders", "odometry", "obstacle", "cmd/wheels")
TICK = os.sysconf("SC_CLK_TCK")


class FleetMonitor:
    """Counts, latencies and seq gaps of every robot, from raw samples (thread-safe)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.sensor_at: dict[str, dict[float, float]] = defaultdict(dict)
        self.latency: dict[str, list[float]] = defaultdict(list)
        self.commands: dict[str, list[float]] = defaultdict(list)
        self.last_seq: dict[tuple, int] = {}
        self.gaps: dict[str, int] = defaultdict(int)

    def on_sample(self, key: str, payload: bytes, encoding: str, recv_ns: int) -> None:
        parts = key.split("/")
        if len(parts) < 3:
            return
        robot, suffix = parts[1], "/".join(parts[2:])
        if suffix not in GAP_KEYS:
            return
        try:
            data = P.unpack(payload)
            stamp, seq = float(data["stamp"]), int(data["seq"])
        except (P.ProtocolError, KeyError, TypeError, ValueError):
            return
        t = recv_ns / 1e9
        with self.lock:
            self._count_gap(robot, (key, data.get("source")), seq)
            if suffix == "sensors/proximity":
                seen = self.sensor_at[robot]
                seen[stamp] = t
                if len(seen) > 200:
                    del seen[next(iter(seen))]
            elif suffix == "cmd/wheels":
                self.commands[robot].append(t)
                sent = self.sensor_at[robot].get(stamp)
                if sent is not None:
                    self.latency[robot].append(t - sent)

    def _count_gap(self, robot: str, stream: tuple, seq: int) -> None:
        last = self.last_seq.get(stream)
        if last is not None and seq > last + 1:
            self.gaps[robot] += seq - last - 1
        self.last_seq[stream] = seq

    def reset_window(self) -> None:
        with self.lock:
            self.latency.clear()
            self.commands.clear()
            self.gaps.clear()


def cpu_seconds(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / TICK  # utime, stime
    except (OSError, IndexError, ValueError):
        return 0.0


def _rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def _wait_running(monitor: FleetMonitor, robots: list[str], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with monitor.lock:
            if all(len(monitor.commands.get(r, ())) >= 5 for r in robots):
                return True
        time.sleep(0.2)
    return False


def observe(endpoint: str, robots: list[str], pids: dict[str, int], window: float, start_timeout: float) -> dict:
    """Hear every robot through ``endpoint``: wait until all run, then one window of figures (CPU, RSS of
    ``pids`` by name; a name ``router*`` or ``record`` is not a robot's)."""
    monitor = FleetMonitor()
    with Bus(ZenohOptions(connect=(endpoint,))) as bus:
        bus.subscribe_raw("khepera/**", monitor.on_sample)
        running = _wait_running(monitor, robots, start_timeout)
        cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
        monitor.reset_window()
        t0 = time.monotonic()
        time.sleep(window)
        elapsed = time.monotonic() - t0
        cpu = {name: (cpu_seconds(pid) - cpu0[name]) / elapsed for name, pid in pids.items()}
        rss = {name: _rss_mb(pid) for name, pid in pids.items()}
        with monitor.lock:
            rates = [len(monitor.commands.get(r, ())) / elapsed for r in robots]
            lat = [v for r in robots for v in monitor.latency.get(r, [])]
            gaps = sum(monitor.gaps.values())
    return {"running": running, "window_s": elapsed, "rates": rates, "latency": lat, "seq_gaps": gaps,
            "cpu": cpu, "rss": rss}


def summarise(n: int, obs: dict, *, shape: str, hosts: int = 1, cores: int | None = None,
              recorded_gaps: int | None = None) -> dict:
    """The figures of one run from what ``observe`` heard."""
    lat, rates, cpu, rss = np.asarray(obs["latency"]), obs["rates"], obs["cpu"], obs["rss"]
    services = [name for name in cpu if not name.startswith("router") and name != "record"]
    busiest = max(services, key=lambda s: cpu[s])
    return {
        "robots": n, "shape": shape, "hosts": hosts, "cores": cores or len(os.sched_getaffinity(0)),
        "running": obs["running"], "window_s": obs["window_s"],
        "rate_min": min(rates), "rate_median": float(np.median(rates)),
        "latency_p95_ms": float(np.percentile(lat, 95) * 1e3) if lat.size else float("nan"),
        "latency_p50_ms": float(np.percentile(lat, 50) * 1e3) if lat.size else float("nan"),
        "seq_gaps": obs["seq_gaps"], "processes": len(services), "busiest": (busiest, cpu[busiest]),
        "cpu_per_robot": sum(cpu[s] for s in services) / n,
        "router_cpu": sum(v for k, v in cpu.items() if k.startswith("router")),
        "rss_mb_per_robot": sum(rss[s] for s in services) / n,
        "recorded_gaps": recorded_gaps, "recorder_cpu": cpu.get("record"),
    }


def _start_timeout(n: int) -> float:
    return 30.0 + min(6.0 * n, 270.0)  # [s] a fleet that is not running by then is reported as such


@contextmanager
def _pinned(cores: int | None):
    """Children started inside inherit an affinity to the first ``cores`` CPUs of this process's set."""
    before = os.sched_getaffinity(0)
    if cores:
        os.sched_setaffinity(0, sorted(before)[:cores])
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


def run_fleet(n: int, window: float = 10.0, arena: str = "paper", start_timeout: float | None = None,
              record_to: str | None = None, shape: str = SHAPES[0], cores: int | None = None) -> dict:
    """Start N robots in ``shape`` (and, with ``record_to``, one recorder of them all) on one router, measure
    one window, stop them; the figures of that N (``recorded_gaps``: the recording's, read back with
    ``info``). ``cores`` pins the router, the robots and the recorder to that many CPUs."""
    from khepera.tools.record.info import info
    from khepera.tools.cli.up import start_stack

    specs = fleet_specs(n, arena=arena, rate=RATE, shape=shape)
    if record_to:
        specs.append(ServiceSpec("record", "record", [record_to]))
    with _pinned(cores):
        launcher, endpoint = start_stack(specs, ZenohOptions(), restart=False, log_level="warning",
                                         router_port=free_port())
        try:
            launcher.start()
            pids = {name: c.proc.pid for name, c in launcher.children.items()}
            obs = observe(endpoint, robot_names(n), pids, window, start_timeout or _start_timeout(n))
        finally:
            launcher.stop()
    return summarise(n, obs, shape=shape, cores=cores,
                     recorded_gaps=info(record_to)["gaps"] if record_to else None)


class _HostLauncher(Launcher):
    """A launcher whose children run on one host of a ``HostPair``."""

    def __init__(self, prefix: list[str], *args, **kw):
        super().__init__(*args, **kw)
        self.prefix = prefix

    def argv(self, spec: ServiceSpec) -> list[str]:
        return self.prefix + super().argv(spec)


def run_two_hosts(n: int, window: float = 10.0, arena: str = "paper", record_to: str | None = None,
                  shape: str = SHAPES[0]) -> dict:
    """N robots split over two namespaces, each with its router, the routers linked; the monitor and the
    recorder on host a (which runs the first ``n // 2`` robots: one robot runs on b, across the link)."""
    from khepera.tools.record.info import info
    from khepera.tools.fleet.netns import HostPair

    port, on_a = 7447, n // 2
    with HostPair() as pair:
        ep = {h: f"tcp/{pair.address(h)}:{port}" for h in ("a", "b")}
        routers = {"a": ["--listen", ep["a"]], "b": ["--listen", ep["b"], "--connect", ep["a"]]}
        fleets = {"a": fleet_specs(on_a, arena=arena, rate=RATE, shape=shape) if on_a else [],
                  "b": fleet_specs(n - on_a, first=on_a, arena=arena, rate=RATE, shape=shape)}
        if record_to:
            fleets["a"].append(ServiceSpec("record", "record", [record_to]))
        launchers = {h: _HostLauncher(pair.prefix(h), [ServiceSpec(f"router-{h}", "router", routers[h], zenoh=False)]
                                      + fleets[h], ZenohOptions(connect=(ep[h],)), log_level="warning")
                     for h in ("a", "b")}
        try:
            for h, launcher in launchers.items():
                launcher.start(launcher.specs[:1])
                if not pair.wait_port(h, port):
                    raise RuntimeError(f"the router of host {h} did not open {ep[h]}")
            for launcher in launchers.values():
                launcher.start()
            pids = {name: c.proc.pid for lr in launchers.values() for name, c in lr.children.items()}
            obs = _observe_on(pair.prefix("a"), ep["a"], robot_names(n), pids, window, _start_timeout(n))
        finally:
            for launcher in launchers.values():
                launcher.stop()
    return summarise(n, obs, shape=shape, hosts=2, recorded_gaps=info(record_to)["gaps"] if record_to else None)


def _observe_on(prefix: list[str], endpoint: str, robots: list[str], pids: dict[str, int], window: float,
                start_timeout: float) -> dict:
    """``observe`` in a process started with ``prefix`` (on another host); its figures come back as JSON."""
    argv = [*prefix, sys.executable, "-m", "khepera.tools.perf.fleet", json.dumps(
        {"endpoint": endpoint, "robots": robots, "pids": pids, "window": window, "start_timeout": start_timeout})]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=window + start_timeout + 60)
    if out.returncode:
        raise RuntimeError(f"the monitor failed: {out.stderr.strip()[-500:]}")
    return json.loads(out.stdout)


def knee(rows: list[dict]) -> int:
    """Largest N whose every robot reaches 95 % of the rate with p95 latency under one period."""
    return max((r["robots"] for r in rows if holds(r)), default=0)


def figure_rows(r: dict) -> list[dict]:
    """The perf rows of one run; each also carries the run's size, shape, hosts, cores and ``metric``."""
    n = r["robots"]
    where = f"{r['shape']}, {r['hosts']} host{'s' if r['hosts'] > 1 else ''}, {r['cores']} cores"
    tag = {"robots": n, "shape": r["shape"], "hosts": r["hosts"], "cores": r["cores"]}
    rows = [
        {"figure": f"fleet {n}: rate per robot (min)", "value": r["rate_min"], "baseline": RATE, "unit": "Hz",
         "metric": "rate", "note": f"{where}; median {r['rate_median']:.2f} Hz over {r['window_s']:.0f} s"
                                   + ("" if r["running"] else "; not every robot started in time")},
        {"figure": f"fleet {n}: sensor->cmd p95", "value": r["latency_p95_ms"], "baseline": 1e3 / RATE,
         "unit": "ms", "metric": "p95", "note": f"{where}; p50 {r['latency_p50_ms']:.1f} ms; baseline: one period"},
        {"figure": f"fleet {n}: seq gaps", "value": r["seq_gaps"], "baseline": None, "unit": "msgs",
         "metric": "gaps", "note": f"{where}; proximity, encoders, odometry, obstacle, cmd/wheels"},
        {"figure": f"fleet {n}: recorded seq gaps", "value": r["recorded_gaps"], "baseline": None, "unit": "msgs",
         "metric": "recorded_gaps", "note": f"{where}; one recorder of all keys, read back with info"},
        {"figure": f"fleet {n}: CPU per robot", "value": r["cpu_per_robot"] * 100, "baseline": None, "unit": "%",
         "metric": "cpu", "note": f"{where}; {r['processes']} processes; router {r['router_cpu'] * 100:.0f} %; "
                                  f"busiest {r['busiest'][0]} {r['busiest'][1] * 100:.0f} %"},
        {"figure": f"fleet {n}: RSS per robot", "value": r["rss_mb_per_robot"], "baseline": None, "unit": "MB",
         "metric": "rss", "note": where},
    ]
    return [{**row, **tag} for row in rows if row["value"] is not None]


def holds(r: dict) -> bool:
    """Every robot at >= 95 % of the rate with a p95 latency under one period."""
    return bool(r["running"] and r["rate_min"] >= 0.95 * RATE and r["latency_p95_ms"] < 1e3 / RATE)


def next_size(results: list[dict], limit: int = 256, mem_available_mb: float | None = None) -> int | None:
    """Twice the last size while it holds (under ``limit``, its projected memory in half of what is
    available); after the first failure one size halfway between the largest that held and it; else None."""
    last, tried = results[-1], {r["robots"] for r in results}
    held = max((r["robots"] for r in results if holds(r)), default=0)
    failed = min((r["robots"] for r in results if not holds(r)), default=None)
    if failed is not None:
        mid = (held + failed) // 2
        return mid if held and failed >= 2 * held and mid not in tried else None
    n = 2 * last["robots"]
    if n > limit or (mem_available_mb is not None and n * last["rss_mb_per_robot"] > mem_available_mb / 2):
        return None
    return n


def _mem_available_mb() -> float | None:
    try:
        with open("/proc/meminfo") as f:
            return next(int(line.split()[1]) / 1024 for line in f if line.startswith("MemAvailable:"))
    except (OSError, StopIteration, ValueError):
        return None


def sweep(sizes: tuple[int, ...], window: float, *, shape: str = SHAPES[0], hosts: int = 1,
          cores: int | None = None, beyond: bool = False) -> list[dict]:
    """One run per size, each with a recorder of the whole fleet; ``beyond``: then double while it holds."""
    out: list[dict] = []
    todo = list(sizes)
    with tempfile.TemporaryDirectory() as tmp:
        while todo:
            n = todo.pop(0)
            path = os.path.join(tmp, f"fleet{n}.mcap")
            if hosts == 2:
                out.append(run_two_hosts(n, window, record_to=path, shape=shape))
            else:
                out.append(run_fleet(n, window, record_to=path, shape=shape, cores=cores))
            log.info("fleet run: %s", json.dumps(out[-1]))
            more = next_size(out, mem_available_mb=_mem_available_mb()) if beyond and not todo else None
            if more:
                todo.append(more)
    return out


def knee_row(results: list[dict], shape: str, hosts: int = 1, cores: int | None = None) -> dict:
    cores = cores or len(os.sched_getaffinity(0))
    return {"figure": f"fleet knee, {hosts} host(s), {cores} core(s)", "value": knee(results), "baseline": None,
            "unit": "robots", "metric": "knee", "shape": shape, "hosts": hosts, "cores": cores,
            "note": f"{shape}; largest N at >= 95 % rate and p95 < 1 period"}


def measure(quick: bool = False, sizes: tuple[int, ...] | None = None) -> list[dict]:
    """Both process shapes on one router, the second on two hosts and pinned to one core; the knees."""
    from khepera.tools.fleet.netns import unavailable_reason

    sizes = sizes or ((1, 2, 4) if quick else (1, 2, 4, 8, 16))
    window = 5.0 if quick else 10.0
    rows, knees = [], {}
    for shape in SHAPES[:2]:
        results = sweep(sizes, window, shape=shape, beyond=not quick)
        rows += [row for r in results for row in figure_rows(r)] + [knee_row(results, shape)]
        knees[shape] = knee(results)
    reason = unavailable_reason()
    if reason:
        rows.append({"figure": "fleet on two hosts", "value": float("nan"), "baseline": None, "unit": "",
                     "note": f"skipped: {reason}"})
    else:
        results = sweep(sizes, window, shape=SHAPES[1], hosts=2, beyond=not quick)
        rows += [row for r in results for row in figure_rows(r)] + [knee_row(results, SHAPES[1], hosts=2)]
    return rows + core_rows(sizes, window, knees[SHAPES[1]], quick)


def core_rows(sizes: tuple[int, ...], window: float, knee_all: int, quick: bool) -> list[dict]:
    """What one more core buys: the knee pinned to one core against the knee on all of them."""
    ncores = len(os.sched_getaffinity(0))
    if ncores < 2:
        return [{"figure": "fleet: one more core", "value": float("nan"), "baseline": None, "unit": "",
                 "note": "skipped: this process may use only one CPU"}]
    results = sweep(sizes, window, shape=SHAPES[1], cores=1, beyond=not quick)
    return [row for r in results for row in figure_rows(r)] + [knee_row(results, SHAPES[1], cores=1), {
        "figure": f"fleet knee, {ncores} cores / 1 core", "value": knee_all, "baseline": knee(results),
        "unit": "robots", "metric": "core_gain", "shape": SHAPES[1], "hosts": 1, "cores": ncores,
        "note": "what the other core(s) buy, measured: both sweeps in this run"}]


if __name__ == "__main__":  # the monitor of run_two_hosts, run inside a host's namespace
    args = json.loads(sys.argv[1])
    print(json.dumps(observe(args["endpoint"], args["robots"], args["pids"], args["window"],
                             args["start_timeout"])))
