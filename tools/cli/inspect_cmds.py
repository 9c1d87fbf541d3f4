"""``khepera topics | hz | bw | show``: what is on the network, how fast, how big, and what it means."""

from __future__ import annotations

import threading
import time
from collections import defaultdict

import click

from khepera import protocol as P
from khepera.tools.cli import topic_stats as T
from khepera.tools.cli.zopts import zenoh_options


def complete_key(ctx, param, incomplete: str) -> list[str]:
    """Shell completion of a key argument (the contract's keys, relative to the robot)."""
    keys = [k.replace("<service>", "*") for k in T.topic_names()] + ["**", "sensors/**"]
    return [k for k in keys if k.startswith(incomplete)]


def complete_name(ctx, param, incomplete: str) -> list[str]:
    """Shell completion of ``show``: keys and services."""
    return complete_key(ctx, param, incomplete) + [s for s in T.service_names() if s.startswith(incomplete)]


def resolve_pattern(key: str, robot: str) -> tuple[str, type[P.Message] | None]:
    """A user's key (relative or full, wildcards allowed) as a key expression, and its message class when the
    key is one of the contract's; an unknown key or a malformed expression is a usage error listing the keys."""
    from khepera.services.node.runtime import valid_key_expr

    full = P.resolve(key, robot)
    if "*" in full:
        if not valid_key_expr(full):
            raise click.BadParameter(f"{full!r} is not a zenoh key expression", param_hint="KEY")
        return full, P.Stats if full.endswith("/stats/*") else None
    try:
        return full, P.message_type(full)
    except P.ProtocolError:
        raise click.BadParameter(T.unknown_key(key), param_hint="KEY") from None


def _bus(zopts):
    from khepera.services.node.runtime import Bus

    try:
        return Bus(zopts)
    except ConnectionError as exc:
        raise click.ClickException(str(exc)) from None


def _stop_event() -> threading.Event:
    from khepera.services.node.runtime import install_stop_handlers

    stop = threading.Event()
    install_stop_handlers(stop)
    return stop


class Meters:
    """One RateMeter per key, fed from a zenoh callback thread."""

    def __init__(self, window: int = 1000):
        self.window = window
        self.lock = threading.Lock()
        self.meters: dict[str, T.RateMeter] = {}
        self.schemas: dict[str, str] = {}
        self.stats: dict[str, P.Stats] = {}

    def on_sample(self, key: str, payload: bytes, encoding: str, recv_ns: int) -> None:
        with self.lock:
            self.meters.setdefault(key, T.RateMeter(self.window)).add(recv_ns / 1e9, len(payload))
            self.schemas[key] = T.schema_of(encoding)
        if "/stats/" in key:
            try:
                st = P.decode(P.Stats, payload)
            except P.ProtocolError:
                return
            self.stats[st.service] = st

    def take(self) -> dict[str, T.RateMeter]:
        with self.lock:
            out, self.meters = self.meters, {}
            return out


def _measure(zopts, key: str, duration: float | None, show, window: int) -> None:
    """Print ``show(key, meter)`` for every key matching ``key`` once a second, until Ctrl-C or ``duration``."""
    full, _ = resolve_pattern(key, zopts.robot)
    meters = Meters(window)
    stop = _stop_event()
    seen: dict[str, T.RateMeter] = {}
    with _bus(zopts) as bus:
        bus.subscribe_raw(full, meters.on_sample)
        end = time.monotonic() + duration if duration else None
        while not stop.wait(1.0):
            with meters.lock:
                seen = dict(meters.meters)
            for k in sorted(seen):
                click.echo(f"{k}: {show(seen[k])}")
            if end is not None and time.monotonic() >= end:
                break
    if not seen:
        raise click.ClickException(f"no samples on {full}")


EPILOG_HZ = """\b
Examples:
  khepera hz odometry
  khepera hz 'sensors/*' --duration 5
"""


def _meter_options(fn):
    """The zenoh options, KEY, --window and --duration of ``hz`` and ``bw``."""
    fn = click.option("--duration", type=click.FloatRange(min=0.1, max=86400), default=None,
                      help="Exit after this many seconds (exit 1 if nothing arrived).")(fn)
    fn = click.option("--window", type=click.IntRange(2, 100000), default=100, show_default=True,
                      help="Samples the statistics are taken over.")(fn)
    return zenoh_options(click.argument("key", shell_complete=complete_key)(fn))


@click.command("hz", epilog=EPILOG_HZ)
@_meter_options
def hz(zopts, key: str, window: int, duration: float | None) -> None:
    """Print the rate of KEY and the min / max / std dev of its period, once a second (like ros2 topic hz)."""
    _measure(zopts, key, duration, T.RateMeter.hz_line, window)


@click.command("bw", epilog=EPILOG_HZ.replace("hz", "bw"))
@_meter_options
def bw(zopts, key: str, window: int, duration: float | None) -> None:
    """Print the bandwidth of KEY and its sample sizes, once a second (like ros2 topic bw)."""
    _measure(zopts, key, duration, T.RateMeter.bw_line, window)


def _roles(stats: dict[str, P.Stats]) -> dict[str, dict[str, list[str]]]:
    """key -> {"pub": services, "sub": services} from the services' per-key counters."""
    roles: dict[str, dict[str, list[str]]] = defaultdict(lambda: {"pub": [], "sub": []})
    for service, st in sorted(stats.items()):
        for k, c in (st.counters.get("keys") or {}).items():
            if isinstance(c, dict) and c.get("published"):
                roles[k]["pub"].append(service)
            if isinstance(c, dict) and c.get("received"):
                roles[k]["sub"].append(service)
    return roles


def topic_table(meters: dict[str, T.RateMeter], schemas: dict[str, str], stats: dict[str, P.Stats],
                span: float) -> list[str]:
    """The rows of ``khepera topics``: every key seen or counted, its schema, live rate, publishers, readers."""
    roles = _roles(stats)
    keys = sorted(set(meters) | {k for k in roles if "/srv/" not in k})
    rows = [("KEY", "SCHEMA", "RATE", "PUBLISHERS", "SUBSCRIBERS")]
    for k in keys:
        m = meters.get(k)
        rate = f"{(m.rate() if m.count >= 3 else m.count / span):.1f} Hz" if m else "0 Hz"
        schema = schemas.get(k) or next((c.SCHEMA for c in T.lookup(k) if not issubclass(c, P.Request)), "?")
        rows.append((k, schema, rate, ",".join(roles[k]["pub"]) or "?", ",".join(roles[k]["sub"]) or "-"))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    return ["  ".join(r[i].ljust(widths[i]) for i in range(4)) + "  " + r[4] for r in rows]


@click.command("topics", epilog="""\b
Examples:
  khepera topics                 # what is published now, by whom, how fast
  khepera topics --watch         # refresh every --duration seconds
  khepera topics --all-robots
""")
@zenoh_options
@click.option("--duration", type=click.FloatRange(min=0.2, max=600), default=2.0, show_default=True,
              help="Seconds to listen before printing (rates are over this span).")
@click.option("--watch", is_flag=True, help="Keep listening and print the table every --duration seconds.")
@click.option("--all-robots", is_flag=True, help="Every robot's keys, not only --robot's.")
def topics(zopts, duration: float, watch: bool, all_robots: bool) -> None:
    """List the keys on the network with schema, live rate, publishers and subscribers (like ros2 topic list -v).

    Publishers and subscribers come from each service's stats/<service> counters; a
    key nobody's stats claim (a `khepera pub`, a replay) shows '?' as its publisher.
    """
    meters = Meters()
    stop = _stop_event()
    robot = "*" if all_robots else zopts.robot
    with _bus(zopts) as bus:
        bus.subscribe_raw(f"{P.keys.ROOT}/{robot}/**", meters.on_sample)
        while True:
            start = time.monotonic()
            interrupted = stop.wait(duration)
            if interrupted and watch:
                break
            alive = bus.alive_services(robot, timeout=0.5)
            rows = topic_table(meters.take(), meters.schemas, meters.stats, time.monotonic() - start)
            if watch:
                click.echo(time.strftime("-- %H:%M:%S"))
            click.echo("\n".join(rows))
            click.echo("services alive: " + (", ".join(f"{r}/{s}" for r, s in alive) or "none"))
            if interrupted or not watch:
                break


@click.command("show", epilog="""\b
Examples:
  khepera show odometry
  khepera show sensors/proximity
  khepera show srv/goal          (the goal service; 'goal' alone shows the topic and the service)
  khepera show khepera.Stats/1
""")
@click.argument("name", shell_complete=complete_name)
def show(name: str) -> None:
    """Show the fields of a key's message or a service's request: type, unit, range and meaning (from protocol/)."""
    found = T.lookup(name)
    if not found:
        raise click.BadParameter(f"{name!r} is neither a key nor a service; keys: {', '.join(T.topic_names())}; "
                                 f"services: {', '.join(T.service_names())}", param_hint="NAME")
    click.echo("\n\n".join("\n".join(T.describe(cls)) for cls in found))
