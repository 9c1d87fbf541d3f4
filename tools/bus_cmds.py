"""``khepera ps | echo | pub | call``: look at and talk to a running stack."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import queue
import sys
import threading
import time

import click

from khepera import protocol as P
from khepera.services.runtime import Bus, install_stop_handlers
from khepera.tools.zopts import zenoh_options


def _bus(zopts) -> Bus:
    try:
        return Bus(zopts)
    except ConnectionError as exc:
        raise click.ClickException(str(exc)) from None


@click.command("ps")
@zenoh_options
@click.option("--all-robots", is_flag=True, help="List every robot's services, not only --robot's.")
@click.option("--timeout", default=1.0, show_default=True, help="Seconds to wait for liveliness replies.")
@click.option("--watch", is_flag=True, help="Keep running and print services as they come and go.")
@click.option("--stats", "with_stats", is_flag=True, help="Also show each service's counters (from stats/<service>).")
def ps(zopts, all_robots: bool, timeout: float, watch: bool, with_stats: bool) -> None:
    """List the live services (their liveliness tokens <ns>/alive/<service>)."""
    robot = "*" if all_robots else zopts.robot
    with _bus(zopts) as bus:
        if not watch:
            stats: dict[str, P.Stats] = {}
            if with_stats:
                bus.subscribe(P.Stats, lambda m, k: stats.__setitem__(k, m), key=f"khepera/{robot}/stats/*")
            rows = bus.alive_services(robot, timeout=timeout)
            if with_stats:
                time.sleep(1.2)  # stats come once a second
            for r, service in rows:
                st = stats.get(f"khepera/{r}/stats/{service}")
                click.echo(f"{r}\t{service}" + (f"\t{_stats_line(st)}" if st else ""))
            if not rows:
                click.echo("no live services", err=True)
            return
        stop = threading.Event()
        install_stop_handlers(stop)
        bus.watch_alive(lambda key, up: click.echo(f"{'+' if up else '-'} {key}"), robot)
        stop.wait()


def _stats_line(st: P.Stats) -> str:
    c = dict(st.counters)
    keys = c.pop("keys", {}) or {}
    total = {k: sum(int(v.get(k, 0)) for v in keys.values() if isinstance(v, dict))
             for k in ("received", "invalid", "published")}
    extra = {k: v for k, v in c.items() if k not in ("pid", "host") and not isinstance(v, (dict, list))}
    shown = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in list(extra.items())[:8])
    return (f"pid {c.get('pid')}@{c.get('host')}  in {total['received']} (invalid {total['invalid']}) "
            f"out {total['published']}  {shown}")


def _jsonable(msg: P.Message) -> dict:
    return P.to_dict(msg)


@click.command("echo")
@zenoh_options
@click.argument("key")
@click.option("-n", "--count", type=click.IntRange(min=1), default=None, help="Exit after N messages.")
@click.option("--json", "as_json", is_flag=True, help="One JSON object per line.")
@click.option("--timeout", type=float, default=None, help="Exit (code 1) if nothing arrives for this many seconds.")
def echo(zopts, key: str, count: int | None, as_json: bool, timeout: float | None) -> None:
    """Print decoded, validated messages on KEY (full, or relative: odometry, sensors/proximity)."""
    full = P.resolve(key, zopts.robot)
    try:
        cls = P.message_type(full.replace("*", "x") if full.endswith("stats/*") else full)
    except P.ProtocolError as exc:
        raise click.BadParameter(str(exc), param_hint="KEY") from None
    inbox: queue.Queue = queue.Queue()
    stop = threading.Event()
    install_stop_handlers(stop)
    with _bus(zopts) as bus:
        bus.subscribe(cls, lambda msg, k: inbox.put((k, msg)), key=full)
        seen, last = 0, time.monotonic()
        while not stop.is_set() and (count is None or seen < count):
            try:
                k, msg = inbox.get(timeout=0.1)
            except queue.Empty:
                if timeout is not None and time.monotonic() - last > timeout:
                    raise click.ClickException(f"no message on {full} for {timeout} s")
                continue
            seen, last = seen + 1, time.monotonic()
            if as_json:
                click.echo(json.dumps({"key": k, **_jsonable(msg)}))
            else:
                click.echo(f"{k}: {msg}")
            sys.stdout.flush()


MAX_PUB_RATE = 1000.0  # [Hz]: above it, pub is a load generator, not a tool
MAX_PUB_COUNT = 10_000_000


def _finite(ctx, param, value):
    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"{value} is not a finite number")
    return value


def default_source() -> str:
    """The ``source`` of what this process publishes: unique per process on this host."""
    return f"user-{os.getpid()}"


@click.command("pub")
@zenoh_options
@click.argument("key")
@click.argument("fields")
@click.option("-r", "--rate", type=click.FloatRange(min=0.0, max=MAX_PUB_RATE, min_open=True), default=None,
              callback=_finite, help=f"Publish repeatedly at this rate [Hz] until Ctrl-C (at most {MAX_PUB_RATE:g}).")
@click.option("-n", "--count", type=click.IntRange(min=1, max=MAX_PUB_COUNT), default=None,
              help="Publish N times (with --rate).")
@click.option("--wait", type=click.FloatRange(min=0.0, max=60.0), default=0.5, show_default=True, callback=_finite,
              help="Seconds to wait for subscribers before the first put.")
def pub(zopts, key: str, fields: str, rate: float | None, count: int | None, wait: float) -> None:
    """Publish FIELDS (a JSON object) on KEY, validated against the key's schema.

    A message with a ``source`` field (cmd/wheels) gets ``user-<pid>`` unless FIELDS sets it,
    so two ``khepera pub`` processes number their messages apart.

    \b
    Examples:
      khepera pub cmd/wheels '{"left": 3, "right": 3}'
      khepera pub cmd/wheels '{"left": 0, "right": 0}' --rate 10 --count 20
    """
    full = P.resolve(key, zopts.robot)
    try:
        cls = P.message_type(full)
        data = json.loads(fields)
        if not isinstance(data, dict):
            raise click.BadParameter("FIELDS must be a JSON object", param_hint="FIELDS")
        data.setdefault("stamp", time.time())
        data.setdefault("seq", 0)  # the bus numbers what it publishes
        if "source" in {f.name for f in dataclasses.fields(cls)}:
            data.setdefault("source", default_source())
        msg = P.from_dict(cls, data)
    except json.JSONDecodeError as exc:
        raise click.BadParameter(f"not JSON: {exc}", param_hint="FIELDS") from None
    except P.ProtocolError as exc:
        raise click.BadParameter(str(exc), param_hint="FIELDS") from None
    stop = threading.Event()
    install_stop_handlers(stop)
    with _bus(zopts) as bus:
        stop.wait(wait)
        sent = 0
        while not stop.is_set():
            bus.publish(P.codec.replace(msg, stamp=time.time()), key=full)
            sent += 1
            if rate is None or (count is not None and sent >= count):
                break
            stop.wait(1.0 / rate)
        time.sleep(0.1)  # let the last put leave before the session closes
    click.echo(f"published {sent} message(s) on {full}", err=True)


SERVICES = {r.SUFFIX.split("/", 1)[1]: r for r in P.REQUESTS}


@click.command("call")
@zenoh_options
@click.argument("service", type=click.Choice(sorted(SERVICES)))
@click.argument("fields", default="{}")
@click.option("--timeout", default=5.0, show_default=True)
def call(zopts, service: str, fields: str, timeout: float) -> None:
    """Call SERVICE (srv/<service>) with FIELDS (a JSON object) and print every reply.

    Each reply is one JSON line, after the service that sent it (its "service" field
    and its zenoh id). Two replies that claim the same service name are flagged: one of
    them is an impostor or a second copy (exit 1).

    \b
    Examples:
      khepera call goal '{"x": 0.2, "y": 0.2}'
      khepera call phase '{"phase": "test"}'
      khepera call reset            (answered by the sim and the odometry)
    """
    cls = SERVICES[service]
    try:
        req = P.from_dict(cls, json.loads(fields))
    except (json.JSONDecodeError, P.ProtocolError) as exc:
        raise click.BadParameter(str(exc), param_hint="FIELDS") from None
    with _bus(zopts) as bus:
        replies = bus.call_from(req, timeout=timeout, all_servers=True)
    if not replies:
        raise click.ClickException(f"no service answered on {P.key(cls, zopts.robot)}")
    for zid, r in replies:
        click.echo(f"{r.get('service', '?')} ({zid or 'unknown zid'}): " + json.dumps(r, default=_json_default))
    twice = duplicate_services(replies)
    for name, zids in twice.items():
        click.echo(f"warning: {len(zids)} answers claim to be {name!r} (zids {', '.join(zids)}): "
                   "an impostor or a second copy of the service", err=True)
    if twice or not all(r.get("ok") for _, r in replies):
        sys.exit(1)


def _json_default(v):
    return v if not isinstance(v, float) or math.isfinite(v) else None


def duplicate_services(replies: list[tuple[str, dict]]) -> dict[str, list[str]]:
    """Service names that answered more than once, with the zenoh ids of the answers."""
    by_name: dict[str, list[str]] = {}
    for zid, r in replies:
        by_name.setdefault(str(r.get("service", "?")), []).append(zid or "?")
    return {name: zids for name, zids in by_name.items() if len(zids) > 1}
