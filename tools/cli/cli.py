"""``khepera``: the one command line of the stack (lazy subcommands: --help imports no zenoh)."""

from __future__ import annotations

import importlib
import logging
import sys

import click

from khepera.protocol.errors import ConfigError, KheperaError

# name -> (module, attribute, one-line help); modules are imported only when the command runs
COMMANDS = {
    "router": ("khepera.tools.cli.router_cmd", "command", "Run a zenoh router session (loopback by default)."),
    "up": ("khepera.tools.cli.up", "command", "Start a set of services, each its own process."),
    "ps": ("khepera.tools.cli.bus_cmds", "ps", "List live services (liveliness tokens)."),
    "topics": ("khepera.tools.cli.inspect_cmds", "topics", "List the keys on the network: schema, rate, publishers."),
    "echo": ("khepera.tools.cli.bus_cmds", "echo", "Print decoded messages of a key (wildcards, --field)."),
    "hz": ("khepera.tools.cli.inspect_cmds", "hz", "Rate of a key and the spread of its period."),
    "bw": ("khepera.tools.cli.inspect_cmds", "bw", "Bandwidth of a key and its sample sizes."),
    "show": ("khepera.tools.cli.inspect_cmds", "show", "Fields of a key's message or a service's request."),
    "pub": ("khepera.tools.cli.bus_cmds", "pub", "Publish a validated message."),
    "call": ("khepera.tools.cli.bus_cmds", "call", "Call a service (srv/goal, srv/phase, ...)."),
    "sim": ("khepera.tools.cli.service_cmds", "sim", "The 2D simulator service (stands in for the robot)."),
    "driver": ("khepera.tools.cli.service_cmds", "driver", "The Khepera I serial driver service."),
    "odometry": ("khepera.tools.cli.service_cmds", "odometry", "The odometry estimator service."),
    "obstacles": ("khepera.tools.cli.service_cmds", "obstacles", "The obstacle detector (IR sums + Braitenberg)."),
    "goals": ("khepera.tools.cli.service_cmds", "goals", "The goal manager service."),
    "learner": ("khepera.tools.cli.service_cmds", "learner", "The SOM-Q learner service."),
    "fleet-host": ("khepera.tools.cli.fleet_host", "command", "Several robots' services in one process (a fleet)."),
    "record": ("khepera.tools.cli.record_cmds", "record", "Record keys to an MCAP file."),
    "replay": ("khepera.tools.cli.record_cmds", "replay", "Republish an MCAP recording onto zenoh."),
    "info": ("khepera.tools.cli.record_cmds", "info", "Summarise an MCAP recording."),
    "recover": ("khepera.tools.cli.record_cmds", "recover", "Rebuild an MCAP file a crash left unfinished."),
    "convert": ("khepera.tools.cli.record_cmds", "convert", "Rewrite a recording as json with the Foxglove channels."),
    "plot": ("khepera.tools.cli.record_cmds", "plot", "Plot a recording (Fig. 4, trajectory, IR, wheels)."),
    "view": ("khepera.tools.cli.view_cmd", "command", "Watch the robot live in a browser page, or play a recording."),
    "bridge": ("khepera.tools.cli.bridge_cmd", "command", "Serve the robot's keys to Foxglove over its WebSocket."),
    "demo": ("khepera.tools.cli.demo", "command", "The paper's experiment end to end, in the simulator."),
    "bench": ("khepera.tools.bench.bench", "command", "Learning quality over arenas x seeds, with baselines."),
    "bench-ablation": ("khepera.tools.bench.ablation", "main", "The option table of docs/algorithm.md (leave-one-out)."),
    "perf": ("khepera.tools.perf.perf", "command", "Speed figures, each as a ratio to a baseline."),
    "reliability": ("khepera.tools.cli.reliability", "command", "docs/reliability.md from a full test run's rows."),
}


class LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module, attr, _ = COMMANDS[name]
        return getattr(importlib.import_module(module), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        with formatter.section("Commands"):
            formatter.write_dl([(n, h) for n, (_, _, h) in COMMANDS.items()])


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--log-level", type=click.Choice(["debug", "info", "warning", "error"]), default="info",
              show_default=True)
@click.option("--debug", is_flag=True, help="Show tracebacks of runtime errors.")
@click.version_option(package_name="khepera-somq")
def cli(log_level: str, debug: bool) -> None:
    """Self-organizing-map Q-learning for the Khepera I robot, as a distributed zenoh stack."""
    logging.basicConfig(level=log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s %(levelname).1s %(name)s: %(message)s", datefmt="%H:%M:%S")


def main(argv: list[str] | None = None) -> None:
    """Run ``khepera``: usage errors and unusable configurations exit 2, runtime errors exit 1 with one line
    (``--debug`` shows their traceback), Ctrl-C exits 130."""
    args = list(sys.argv[1:] if argv is None else argv)
    ctx = None
    try:
        ctx = cli.make_context("khepera", args)
        with ctx:
            rv = cli.invoke(ctx)
        if isinstance(rv, int):
            sys.exit(rv)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except (click.exceptions.Abort, KeyboardInterrupt):
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except ConfigError as exc:  # zenoh configuration files included
        click.echo(f"Error: {exc}", err=True)
        sys.exit(2)
    except (KheperaError, ConnectionError, OSError) as exc:
        if ctx is not None and ctx.params.get("debug"):
            raise
        click.echo(f"Error: {exc}", err=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
