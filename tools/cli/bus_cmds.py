"""``khepera ps | echo | pub | call``: look at and talk to a running stack."""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import queue
import sys
import threading
import time

import click

from khepera import protocol as P
from khepera.protocol.fields import specs
from khepera.services.node.core import LogLimiter
from khepera.services.node.runtime import Bus, install_stop_handlers
from khepera.tools.cli import topic_stats as T
from khepera.tools.cli.inspect_cmds import complete_key, resolve_pattern
from khepera.tools.cli.zopts import zenoh_options

log = logging.getLogger("khepera.echo")


def _bus(zopts) -> Bus:
    try:
        return Bus(zopts)
    except ConnectionError as exc:
        raise click.ClickException(str(exc)) from None


@click.command("ps", epilog="""\b
Examples:
  khepera ps
  khepera ps --stats        # rates out and in per key, invalid input, state (phase, link, ...)
  khepera ps --watch
""")
@zenoh_options
@click.option("--all-robots", is_flag=True, help="List every robot's services, not only --robot's.")
@click.option("--timeout", default=1.0, show_default=True, help="Seconds to wait for liveliness replies.")
@click.option("--watch", is_flag=True, help="Keep running and print services as they come and go.")
@click.option("--stats", "with_stats", is_flag=True,
              help="Also show each service's rates and state (from two of its stats/<service>, ~2 s).")
def ps(zopts, all_robots: bool, timeout: float, watch: bool, with_stats: bool) -> None:
    """List the live services (their liveliness tokens <ns>/alive/<service>)."""
    robot = "*" if all_robots else zopts.robot
    with _bus(zopts) as bus:
        if watch:
            stop = threading.Event()
            install_stop_handlers(stop)
            bus.watch_alive(lambda key, up: click.echo(f"{'+' if up else '-'} {key}"), robot)
            stop.wait()
            return
        history: dict[str, list[P.Stats]] = {}
        if with_stats:
            bus.subscribe(P.Stats, lambda m, k: history.setdefault(k, []).append(m), key=f"khepera/{robot}/stats/*")
        rows = bus.alive_services(robot, timeout=timeout)
        if with_stats:  # stats come once a second: two of each give the rates
            deadline = time.monotonic() + 2.5
            while time.monotonic() < deadline and any(len(history.get(P.stats_key(s, r), [])) < 2 for r, s in rows):
                time.sleep(0.05)
        for r, service in rows:
            seen = history.get(P.stats_key(service, r), [])
            line = T.service_line(seen[-2] if len(seen) > 1 else None, seen[-1]) if seen else ""
            click.echo(f"{r}\t{service}" + (f"\t{line}" if line else ""))
        if not rows:
            click.echo("no live services", err=True)


@click.command("echo", epilog="""\b
Examples:
  khepera echo odometry
  khepera echo 'sensors/**' --count 10
  khepera echo '**'                          (everything of --robot)
  khepera echo sensors/proximity --field values.2 --field stamp
  khepera echo odometry --json | jq .x
""")
@zenoh_options
@click.argument("key", shell_complete=complete_key)
@click.option("-n", "--count", type=click.IntRange(min=1), default=None, help="Exit after N messages.")
@click.option("--json", "as_json", is_flag=True, help="One JSON object per line (full precision).")
@click.option("-f", "--field", "fields", multiple=True, metavar="PATH",
              help="Print only this field (repeatable): x, values.2, counters.steps.")
@click.option("--timeout", type=float, default=None, help="Exit (code 1) if nothing arrives for this many seconds.")
def echo(zopts, key: str, count: int | None, as_json: bool, fields: tuple[str, ...], timeout: float | None) -> None:
    """Print decoded, validated messages on KEY, each after its key.

    KEY is full (khepera/k1/odometry) or relative (odometry, sensors/proximity) and may
    hold wildcards ('*' one chunk, '**' any): each sample is then decoded by its schema.
    """
    full, cls = resolve_pattern(key, zopts.robot)
    if cls is not None:
        _check_fields(cls, fields)
    inbox: queue.Queue = queue.Queue()
    stop = threading.Event()
    install_stop_handlers(stop)
    with _bus(zopts) as bus:
        if cls is not None:
            bus.subscribe(cls, lambda msg, k: inbox.put((k, P.to_dict(msg))), key=full)
        else:
            bus.subscribe_raw(full, lambda k, payload, enc, _: _decode_any(inbox, k, payload, enc))
        seen, last = 0, time.monotonic()
        while not stop.is_set() and (count is None or seen < count):
            try:
                k, data = inbox.get(timeout=0.1)
            except queue.Empty:
                if timeout is not None and time.monotonic() - last > timeout:
                    raise click.ClickException(f"no message on {full} for {timeout} s")
                continue
            seen, last = seen + 1, time.monotonic()
            click.echo(_echo_line(k, data, fields, as_json))
            sys.stdout.flush()


def _check_fields(cls: type, fields: tuple[str, ...]) -> None:
    names = [n for n, _ in specs(cls)]
    for f in fields:
        if f.split(".")[0] not in names:
            raise click.BadParameter(f"{cls.SCHEMA} has no field {f.split('.')[0]!r}; fields: {', '.join(names)}",
                                     param_hint="--field")


_skipped = LogLimiter()


def _decode_any(inbox: queue.Queue, key: str, payload: bytes, encoding: str) -> None:
    """A sample of a wildcard subscription, decoded by its schema (or its key); what does not decode is skipped."""
    cls = P.BY_SCHEMA.get(T.schema_of(encoding))
    try:
        cls = cls or P.message_type(key)
        inbox.put((key, P.to_dict(P.decode(cls, payload))))
    except P.ProtocolError as exc:
        if _skipped.ok(key):
            log.warning("skipped a sample on %s: %s", key, exc)


def _echo_line(key: str, data: dict, fields: tuple[str, ...], as_json: bool) -> str:
    if as_json:
        picked = {f: _field_or_none(data, f) for f in fields} if fields else data
        return json.dumps({"key": key, **picked}, default=_json_default)
    if fields:
        return f"{key}: " + " ".join(f"{f}={T.fmt_value(_field_or_none(data, f))}" for f in fields)
    return T.line(key, data)


def _field_or_none(data: dict, path: str):
    try:
        return T.get_field(data, path)
    except KeyError:
        return None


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
@click.argument("key", shell_complete=complete_key)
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
    except P.ProtocolError:
        raise click.BadParameter(T.unknown_key(key), param_hint="KEY") from None
    try:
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
