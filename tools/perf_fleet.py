"""``khepera perf --only fleet``: N simulated robots on one zenoh network, each at 10 Hz real time.

For N = 1, 2, 4, 8, 16 robots (``--robots`` lists them), every robot's five
services run as their own processes through one embedded router
(``tools/fleet.py``). A monitor session on the same router hears every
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

import os
import tempfile
import threading
import time
from collections import defaultdict

import numpy as np

from khepera import protocol as P
from khepera.services.runtime import Bus
from khepera.services.zconfig import ZenohOptions, free_port
from khepera.tools.fleet import fleet_specs, robot_names
from khepera.tools.launcher import ServiceSpec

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


def _cpu_seconds(pid: int) -> float:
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


def run_fleet(n: int, window: float = 10.0, arena: str = "paper", start_timeout: float | None = None,
              record_to: str | None = None) -> dict:
    """Start N robots (and, with ``record_to``, one recorder of them all), measure one window, stop them;
    returns the figures of that N (``recorded_gaps``: the recording's seq gaps, read back with ``info``)."""
    from khepera.tools.mcap_info import info
    from khepera.tools.up import start_stack

    robots = robot_names(n)
    specs = fleet_specs(n, arena=arena, rate=RATE)
    if record_to:
        specs.append(ServiceSpec("record", "record", [record_to]))
    launcher, endpoint = start_stack(specs, ZenohOptions(), restart=False, log_level="warning",
                                     router_port=free_port())
    monitor = FleetMonitor()
    try:
        launcher.start()
        with Bus(ZenohOptions(connect=(endpoint,))) as bus:
            bus.subscribe_raw("khepera/**", monitor.on_sample)
            running = _wait_running(monitor, robots, start_timeout or 30.0 + 6.0 * n)
            pids = {name: c.proc.pid for name, c in launcher.children.items()}
            cpu0 = {name: _cpu_seconds(pid) for name, pid in pids.items()}
            monitor.reset_window()
            t0 = time.monotonic()
            time.sleep(window)
            elapsed = time.monotonic() - t0
            cpu = {name: (_cpu_seconds(pid) - cpu0[name]) / elapsed for name, pid in pids.items()}
            rss = {name: _rss_mb(pid) for name, pid in pids.items()}
            with monitor.lock:
                rates = [len(monitor.commands.get(r, ())) / elapsed for r in robots]
                lat = np.concatenate([monitor.latency.get(r, []) for r in robots] or [[]])
                gaps = sum(monitor.gaps.values())
    finally:
        launcher.stop()
    services = [name for name in cpu if name not in ("router", "record")]
    return {
        "robots": n, "running": running, "window_s": elapsed,
        "rate_min": min(rates), "rate_median": float(np.median(rates)),
        "latency_p95_ms": float(np.percentile(lat, 95) * 1e3) if lat.size else float("nan"),
        "latency_p50_ms": float(np.percentile(lat, 50) * 1e3) if lat.size else float("nan"),
        "seq_gaps": gaps,
        "cpu_per_robot": sum(cpu[s] for s in services) / n, "router_cpu": cpu.get("router", 0.0),
        "rss_mb_per_robot": sum(rss[s] for s in services) / n,
        "recorded_gaps": info(record_to)["gaps"] if record_to else None,
        "recorder_cpu": cpu.get("record"),
    }


def knee(rows: list[dict]) -> int:
    """Largest N whose every robot reaches 95 % of the rate with p95 latency under one period."""
    ok = [r["robots"] for r in rows
          if r["running"] and r["rate_min"] >= 0.95 * RATE and r["latency_p95_ms"] < 1e3 / RATE]
    return max(ok, default=0)


def measure(quick: bool = False, sizes: tuple[int, ...] | None = None) -> list[dict]:
    sizes = sizes or ((1, 2, 4) if quick else (1, 2, 4, 8, 16))
    window = 5.0 if quick else 10.0
    with tempfile.TemporaryDirectory() as tmp:
        results = [run_fleet(n, window, record_to=os.path.join(tmp, f"fleet{n}.mcap")) for n in sizes]
    rows = []
    for r in results:
        n = r["robots"]
        rows += [
            {"figure": f"fleet {n}: rate per robot (min)", "value": r["rate_min"], "baseline": RATE, "unit": "Hz",
             "note": f"median {r['rate_median']:.2f} Hz over {r['window_s']:.0f} s"
                     + ("" if r["running"] else "; not every robot started in time")},
            {"figure": f"fleet {n}: sensor->cmd p95", "value": r["latency_p95_ms"], "baseline": 1e3 / RATE,
             "unit": "ms", "note": f"p50 {r['latency_p50_ms']:.1f} ms; baseline: one control period"},
            {"figure": f"fleet {n}: seq gaps", "value": r["seq_gaps"], "baseline": None, "unit": "msgs",
             "note": f"proximity, encoders, odometry, obstacle, cmd/wheels; in the recording of all keys: "
                     f"{r['recorded_gaps']}"},
            {"figure": f"fleet {n}: CPU per robot", "value": r["cpu_per_robot"] * 100, "baseline": None, "unit": "%",
             "note": f"router {r['router_cpu'] * 100:.0f} %; RSS {r['rss_mb_per_robot']:.0f} MB per robot"},
        ]
    rows.append({"figure": "fleet knee on this machine", "value": knee(results), "baseline": None, "unit": "robots",
                 "note": f"{os.cpu_count()} cores; largest N at >= 95 % rate and p95 < 1 period"})
    return rows
