"""The one place that turns the common options into a zenoh ``Config``.

Defaults keep everything on this machine: client mode, connecting to the
router on ``tcp/127.0.0.1:7447`` (``khepera router`` / ``khepera up``), no
listening socket, multicast scouting off. A zenoh JSON5 file
(``--zenoh-config``) is taken as it is, except that what it leaves unset of
``connect/endpoints`` (client), ``listen/endpoints`` and
``scouting/multicast/enabled`` gets the defaults above (zenoh's own listen on
every interface and scout by multicast); flags given on the command line are
laid over it.
"""

from __future__ import annotations

import json
import os
import re
import socket
from dataclasses import dataclass, field

from khepera.protocol import DEFAULT_ROBOT
from khepera.protocol.errors import ConfigError
from khepera.protocol.keys import check_name

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
MODES = ("client", "peer", "router")
# [s] zenoh's transport/link/tx/queue/congestion_control/block/wait_before_close: how long a publish with blocking
# congestion control (the bus's) waits on a congested link before zenoh closes that link and the publish returns
BLOCK_WAIT_BEFORE_CLOSE = 5.0
LOCATOR = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream|unixpipe|serial|vsock)/[^\s]+$")


def default_connect() -> tuple[str, ...]:
    """``KHEPERA_CONNECT`` (comma-separated endpoints) or the local router."""
    env = os.environ.get("KHEPERA_CONNECT", "").strip()
    return tuple(e.strip() for e in env.split(",") if e.strip()) or (DEFAULT_ENDPOINT,)


@dataclass(frozen=True)
class ZenohOptions:
    """What every command accepts: ``--robot --mode --connect --listen --zenoh-config``."""

    robot: str = DEFAULT_ROBOT
    mode: str = "client"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    multicast_scouting: bool = False
    extra: tuple[tuple[str, str], ...] = field(default=())  # (json5 key, json5 value) pairs, applied last

    def __post_init__(self) -> None:
        check_name(self.robot)
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {self.mode!r}")
        for e in self.connect + self.listen:
            if not LOCATOR.match(e):
                raise ValueError(f"{e!r} is not a zenoh endpoint (PROTOCOL/ADDRESS, e.g. tcp/127.0.0.1:7447)")

    def as_args(self) -> list[str]:
        """The same options as command-line arguments, for child processes."""
        args = ["--robot", self.robot, "--mode", self.mode]
        for e in self.connect:
            args += ["--connect", e]
        for e in self.listen:
            args += ["--listen", e]
        if self.config_file:
            args += ["--zenoh-config", self.config_file]
        return args

    def settings(self) -> dict[str, object]:
        """The config keys the options set (on top of the file, if any)."""
        out: dict[str, object] = {"mode": self.mode}
        connect = list(self.connect)
        if not connect and self.mode == "client" and not self.config_file:
            connect = list(default_connect())
        if connect:
            out["connect/endpoints"] = connect
        if self.listen:
            out["listen/endpoints"] = list(self.listen)
        elif not self.config_file:
            out["listen/endpoints"] = [] if self.mode == "client" else ["tcp/127.0.0.1:0"]
        if not self.config_file or self.multicast_scouting:
            out["scouting/multicast/enabled"] = self.multicast_scouting
        if self.mode == "client":
            # wait a little for a router that is still starting, instead of failing at once
            out["connect/timeout_ms"] = {"router": -1, "peer": -1, "client": 5000}
        return out


class ZenohConfigError(ConfigError):
    """A zenoh configuration that zenoh refuses: a broken JSON5 file, an unknown key, a mistyped value."""


_RUST_PATH = re.compile(r"\s+at /\S+\.rs:\d+\.?")


_PEST = re.compile(r"-->\s*(\d+):(\d+).*=\s*(.+)$", re.S)  # the JSON5 parser's "--> 3:27 ... = expected ..."
_JSON5_MSG = re.compile(r'msg: "((?:[^"\\]|\\.)*)"')  # Json5Err(Message { msg: "...", ... })


def zenoh_message(exc: Exception) -> str:
    """zenoh's error text in one line, without the Rust source path it ends with."""
    text = _RUST_PATH.sub("", str(exc)).strip()
    pest = _PEST.search(text)
    if pest:
        return f"line {pest.group(1)}, column {pest.group(2)}: {pest.group(3).strip()}"
    msg = _JSON5_MSG.search(text) or re.fullmatch(r'Str\("(.*)"\)', text)
    if msg:
        return msg.group(1).replace('\\"', '"')
    return " ".join(text.split())


def build_config(opts: ZenohOptions):
    """A ``zenoh.Config`` for these options; what zenoh refuses is a :class:`ZenohConfigError` naming the file
    (and zenoh's line) or the key."""
    import zenoh

    try:
        conf = zenoh.Config.from_file(opts.config_file) if opts.config_file else zenoh.Config()
    except zenoh.ZError as exc:
        raise ZenohConfigError(f"zenoh config file {opts.config_file}: {zenoh_message(exc)}") from None
    settings = {**file_gaps(conf, opts.mode), **opts.settings()} if opts.config_file else opts.settings()
    for key, value in [*((k, json.dumps(v)) for k, v in settings.items()), *opts.extra]:
        try:
            conf.insert_json5(key, value)
        except zenoh.ZError as exc:
            raise ZenohConfigError(f"zenoh config key {key!r} = {value}: {zenoh_message(exc)}") from None
    return conf


def file_gaps(conf, mode: str) -> dict[str, object]:
    """The defaults for what a config file leaves to zenoh: the local router (or ``KHEPERA_CONNECT``) for a
    client, loopback listening and no multicast (zenoh's own listen on every interface and scout)."""
    import zenoh

    out: dict[str, object] = {}
    if mode == "client" and not json.loads(conf.get_json("connect/endpoints")):
        out["connect/endpoints"] = list(default_connect())
    if conf.get_json("listen/endpoints") == zenoh.Config().get_json("listen/endpoints"):
        out["listen/endpoints"] = {"client": [], "peer": ["tcp/127.0.0.1:0"], "router": [DEFAULT_ENDPOINT]}[mode]
    if json.loads(conf.get_json("scouting/multicast/enabled")) is None:
        out["scouting/multicast/enabled"] = False
    return out


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def port_is_free(port: int, host: str = "127.0.0.1") -> bool:
    """Whether a router could listen on ``port`` now, bound the way zenoh binds (SO_REUSEADDR, as tokio's
    listeners do): the TIME_WAIT sockets a router that just stopped leaves behind do not count as taken."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
            s.listen(1)
        except OSError:
            return False
    return True
