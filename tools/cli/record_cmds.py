"""``khepera record | replay | info | recover | plot``: MCAP recordings of a running stack."""

from __future__ import annotations

import logging
import queue
import sys
import threading
import time

import click

from khepera.tools.cli.args import load_arena_option, require_mcap
from khepera.tools.cli.zopts import zenoh_options

log = logging.getLogger("khepera.record")
def schema_of(encoding: str) -> str | None:
    """``application/msgpack;khepera.Proximity/1`` -> ``khepera.Proximity/1``."""
    _, sep, schema = encoding.partition(";")
    return schema or None if sep else None


BATCH = 256  # samples a drain hands the recorder at once (about 2 ms of them at 100k msg/s)


class RecordSession:
    """Subscribes to ``keys`` and feeds one Recorder from one thread (nothing dropped: unbounded queue).

    The zenoh callback only puts the sample on a ``SimpleQueue`` (about 0.3 µs against 2.5 µs for a
    ``queue.Queue`` put and get); validation, transcoding and writing run in the draining thread."""

    def __init__(self, bus, recorder, keys: tuple[str, ...], name: str = "recorder"):
        self.bus, self.recorder = bus, recorder
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.alive: set[str] = set()
        self._schemas: dict[str, str | None] = {}  # encoding -> schema name
        put = self.inbox.put
        for k in keys:
            bus.subscribe_raw(k, lambda key, payload, enc, recv: put((key, payload, enc, recv)))
        bus.watch_alive(lambda key, up: self.alive.add(key) if up else None)
        bus.alive(name)

    def drain(self, timeout: float) -> int:
        """Write what arrived (waiting up to ``timeout`` for the first), in batches; flush when due."""
        n = 0
        try:
            batch = [self.inbox.get(timeout=timeout)]
        except queue.Empty:
            batch = []
        while batch:
            n += len(batch)
            self.recorder.on_samples(self._with_schemas(batch))
            batch = self._waiting()
        self.recorder.maybe_flush()
        return n

    def _waiting(self, most: int = BATCH) -> list:
        """Up to ``most`` samples already in the inbox (none waited for)."""
        batch, get = [], self.inbox.get_nowait
        try:
            for _ in range(most):
                batch.append(get())
        except queue.Empty:
            pass
        return batch

    def _with_schemas(self, batch: list) -> list:
        """(key, payload, schema name, recv) from (key, payload, encoding, recv): the encoding parsed once."""
        schemas = self._schemas
        out = []
        for key, payload, enc, recv in batch:
            schema = schemas.get(enc, False)
            if schema is False:
                if len(schemas) >= 256:  # a publisher of ever-new encodings must not grow the cache
                    schemas.clear()
                schema = schemas[enc] = schema_of(enc)
            out.append((key, payload, schema, recv))
        return out

    def run(self, stop: threading.Event, duration: float | None) -> None:
        deadline = None if duration is None else time.monotonic() + duration
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            self.drain(0.1)

    def finish(self):
        self.drain(0.3)
        self.recorder.add_metadata("services", {k: "seen alive" for k in sorted(self.alive)})
        return self.recorder.close()


def keep_previous(out: str) -> str | None:
    """Move an existing recording at ``out`` aside (``run.mcap`` -> ``run.1.mcap``, ...): a restarted
    recorder must never overwrite what a crashed one left. Returns the new name, if any."""
    import os

    if not os.path.isfile(out) or os.path.getsize(out) == 0:
        return None
    stem, ext = os.path.splitext(out)
    n = 1
    while os.path.exists(f"{stem}.{n}{ext or '.mcap'}"):
        n += 1
    aside = f"{stem}.{n}{ext or '.mcap'}"
    os.rename(out, aside)
    return aside


@click.command("record")
@zenoh_options
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--keys", multiple=True, default=("khepera/**",), show_default=True,
              help="Key expressions to record (repeatable).")
@click.option("--json/--msgpack", "as_json", default=True, show_default=True,
              help="Messages as json + jsonschema (Foxglove opens it), or the compact msgpack wire bytes.")
@click.option("--foxglove", "foxglove", is_flag=True,
              help="Also write the standard Foxglove channels (poses, IR, goal, arena, map; as khepera bridge).")
@click.option("--compression", type=click.Choice(["zstd", "lz4", "none"]), default="zstd", show_default=True)
@click.option("--duration", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Stop after this many seconds.")
@click.option("--arena", default=None, help="Arena name to store in the metadata (for plots).")
@click.option("--name", default="recorder", show_default=True, help="Service name (liveliness) of this recorder.")
def record(zopts, out, keys, as_json, foxglove, compression, duration, arena, name) -> None:
    """Record every sample of KEYS to OUT.mcap until Ctrl-C (or --duration).

    OUT is never overwritten: an existing recording is first renamed OUT.1.mcap (OUT.2.mcap, ...),
    and only once the zenoh session is open, so a recorder that cannot connect leaves OUT as it was.
    """
    from khepera.services.node.runtime import Bus, install_stop_handlers
    from khepera.tools.record.writer import RecordError

    _check_writable(out)  # before the session: a bad path is told at once, not after connecting
    stop = threading.Event()
    install_stop_handlers(stop)
    try:
        bus = Bus(zopts, service="recorder")
    except ConnectionError as exc:
        raise click.ClickException(str(exc)) from None
    with bus:
        recorder = _open_recorder(zopts, out, as_json, compression, arena, foxglove)
        session = RecordSession(bus, recorder, tuple(keys), name)
        log.info("recording %s to %s (%s)", ", ".join(keys), out, "json" if as_json else "msgpack")
        try:
            session.run(stop, duration)
        except RecordError as exc:
            raise click.ClickException(str(exc)) from None
        finally:
            summary = session.finish()
    click.echo(summary.format(), err=True)


def foxglove_mapper(arena: str | None):
    """The Foxglove mapping of ``--foxglove`` (the arena's walls and start pose when one is named)."""
    from khepera.tools.record.foxglove import FoxgloveMapper

    return FoxgloveMapper(load_arena_option(arena))


@click.command("convert")
@click.argument("src", type=click.Path(exists=True, dir_okay=False))
@click.argument("dst", type=click.Path(dir_okay=False))
@click.option("--arena", default=None, help="Arena for the Foxglove channels [from the recording's metadata].")
@click.option("--no-foxglove", is_flag=True, help="Only json + jsonschema, without the standard Foxglove channels.")
def convert(src, dst, arena, no_foxglove) -> None:
    """Rewrite a recording (e.g. msgpack) as json + jsonschema with the standard Foxglove channels."""
    from khepera.tools.record.convert import ConvertError
    from khepera.tools.record.convert import convert as do_convert

    require_mcap(src)
    try:
        report = do_convert(src, dst, arena=arena, foxglove=not no_foxglove)
    except ConvertError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(report, err=True)


def _check_writable(out: str) -> None:
    import os

    folder = os.path.dirname(os.path.abspath(out))
    why = ("No such file or directory" if not os.path.isdir(folder) else
           "Is a directory" if os.path.isdir(out) else "Permission denied" if not os.access(folder, os.W_OK) else "")
    if why:
        raise click.ClickException(f"cannot write {out}: {why}")


def _open_recorder(zopts, out: str, as_json: bool, compression: str, arena: str | None, foxglove: bool = False):
    """A Recorder on ``out``, an existing file there first moved aside (never truncated)."""
    from khepera.tools.record.meta import standard_metadata
    from khepera.tools.record.writer import Recorder, RecordError

    meta = standard_metadata(zopts.robot, sys.argv, **({"arena": arena} if arena else {}))
    try:
        aside = keep_previous(out)
    except OSError as exc:
        raise click.ClickException(f"cannot move the existing {out} aside: {exc}") from None
    if aside:
        log.warning("%s exists: kept it as %s (run khepera recover on it if it is unfinished)", out, aside)
    try:
        return Recorder(out, json=as_json, metadata=meta, compression=compression,
                        foxglove=foxglove_mapper(arena) if foxglove else None)
    except RecordError as exc:
        raise click.ClickException(str(exc)) from None


def replay_into(put, path: str, keys: tuple[str, ...] | None, rate: float, loop: bool, stop: threading.Event,
                damage) -> int:
    """Put every message of ``path`` with ``put(key, wire, schema=...)`` at its original timing; the count.

    What a damaged file does not let read is skipped and noted in ``damage`` (once, not per loop).
    """
    from khepera.tools.record.reader import Damage, replay_plan

    sent = 0
    while not stop.is_set():
        t0 = time.monotonic()
        for offset, key, schema, wire in replay_plan(path, keys, rate, damage if not sent else Damage()):
            if stop.wait(max(0.0, t0 + offset - time.monotonic())):
                break
            put(key, wire, schema=schema)
            sent += 1
        if not loop or not sent:
            break
    return sent


def fail_if_damaged(path: str, damage, read: str) -> None:
    """The one-line report of a damaged file, exit code 1 (after the command did what it could)."""
    if damage:
        raise click.ClickException(damage.line(path, read))


@click.command("replay")
@zenoh_options
@click.argument("path", type=click.Path(exists=True, dir_okay=False))
@click.option("--rate", type=click.FloatRange(min=0.0, min_open=True), default=1.0, show_default=True,
              help="Speed factor of the original timing.")
@click.option("--keys", multiple=True, help="Only these key expressions (repeatable).")
@click.option("--loop", is_flag=True, help="Start again at the end, until Ctrl-C.")
def replay(zopts, path, rate, keys, loop) -> None:
    """Republish a recording onto zenoh with its original timing (scaled by --rate).

    A damaged recording is replayed as far as it reads; then one line says what was damaged (exit code 1).
    """
    from khepera.services.node.runtime import Bus, install_stop_handlers
    from khepera.tools.record.reader import Damage

    require_mcap(path)
    stop = threading.Event()
    install_stop_handlers(stop)
    damage = Damage()
    with Bus(zopts, service="replay") as bus:
        bus.alive("replay")
        stop.wait(0.5)  # let subscribers match
        try:
            sent = replay_into(bus.put_raw, path, keys or None, rate, loop, stop, damage)
        except (ValueError, OSError) as exc:
            raise click.ClickException(f"cannot replay {path}: {exc}") from None
        time.sleep(0.1)
    click.echo(f"replayed {sent} message(s) from {path}", err=True)
    fail_if_damaged(path, damage, f"replayed {sent} message(s)")


@click.command("info")
@click.argument("path", type=click.Path(exists=True, dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def info(path, as_json) -> None:
    """Summarise a recording: duration, channels, counts, rates, sequence gaps, metadata.

    A damaged recording is summarised as far as it reads; then one line says what was damaged (exit code 1).
    """
    import json

    from khepera.tools.record.info import format_info
    from khepera.tools.record.info import info as read_info
    from khepera.tools.record.reader import Damage

    damage = Damage()
    try:
        data = read_info(path, damage)
    except (ValueError, OSError) as exc:
        raise click.ClickException(f"{path}: {exc}") from None
    click.echo(json.dumps(data, indent=2, default=str) if as_json else format_info(data))
    fail_if_damaged(path, damage, f"{data['messages']} message(s) read")


@click.command("recover")
@click.argument("src", type=click.Path(exists=True, dir_okay=False))
@click.argument("dst", type=click.Path(dir_okay=False))
def recover(src, dst) -> None:
    """Rebuild a finished, indexed MCAP file from one a crash left unfinished.

    From a damaged file, what reads is copied; then one line says what was damaged (exit code 1).
    """
    from khepera.tools.record.reader import Damage
    from khepera.tools.record.recover import RecoverError
    from khepera.tools.record.recover import recover as do_recover

    damage = Damage()
    try:
        report = do_recover(src, dst, damage)
    except RecoverError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(report.format())
    fail_if_damaged(src, damage, f"{report.messages} message(s) copied to {dst}")


@click.command("plot")
@click.argument("path", type=click.Path(exists=True, dir_okay=False))
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False), default="plots", show_default=True)
@click.option("--arena", default=None,
              help="Arena to draw [a recording: from its metadata; a map: none, the map's odometry frame].")
def plot(path, out_dir, arena) -> None:
    """Fig. 4 (discounted cumulative reward), trajectory, IR traces and wheel commands, as PNG files.

    PATH is a recording (run.mcap) or a learner's map file (map.npz, written by learner --map):
    then OUT/map.png shows the neurons coloured by utility, their links and the route from the start
    (arena frame with --arena, else the map's own odometry frame).

    A damaged recording is plotted as far as it reads; then one line says what was damaged (exit code 1).

    \b
    Examples:
      khepera plot runs/demo-1/run.mcap -o plots
      khepera plot runs/demo-1/map.npz --arena paper -o plots
    """
    from khepera.tools.record.reader import Damage
    from khepera.tools.record.plots import PlotError, plot_recording

    if arena is not None:
        from khepera.sim.arena import load_arena

        try:
            arena = load_arena(arena)  # named by the user: an unknown one is an error, not a silent omission
        except (FileNotFoundError, ValueError, KeyError, TypeError) as exc:
            raise click.BadParameter(f"cannot load the arena: {exc}", param_hint="--arena") from None
    if is_map_file(path):
        click.echo(_plot_map(path, out_dir, arena))
        return
    require_mcap(path)
    damage = Damage()
    try:
        files = plot_recording(path, out_dir, arena, damage)
    except (PlotError, ValueError, OSError) as exc:
        raise click.ClickException(str(exc)) from None
    for f in files:
        click.echo(f)
    fail_if_damaged(path, damage, f"{len(files)} plot(s) written")
    if not files:
        raise click.ClickException(f"{path}: nothing to plot (no learner/step, sim/pose, odometry, "
                                   "sensors/proximity or cmd/wheels messages)")


ZIP_MAGIC = b"PK\x03\x04"


def is_map_file(path: str) -> bool:
    """A learner map (``.npz``: a zip archive) rather than a recording."""
    try:
        with open(path, "rb") as f:
            return path.endswith(".npz") or f.read(len(ZIP_MAGIC)) == ZIP_MAGIC
    except OSError:
        return path.endswith(".npz")


def _plot_map(path: str, out_dir: str, arena) -> str:
    import os

    from khepera.services.somq.store import MapFileError
    from khepera.tools.record.plot_map import plot_map

    try:
        os.makedirs(out_dir, exist_ok=True)
        return plot_map(path, os.path.join(out_dir, "map.png"), arena)
    except MapFileError as exc:
        raise click.ClickException(f"cannot plot the map: {exc}") from None
    except OSError as exc:
        raise click.ClickException(f"cannot write the map plot to {out_dir}: {exc.strerror or exc}") from None
