"""Checks of command-line arguments that several commands share: an arena name, an MCAP file."""

from __future__ import annotations

import click

MCAP_MAGIC = b"\x89MCAP0\r\n"


def require_mcap(path: str) -> None:
    """A clear error for a file that is not an MCAP recording (readers would just see no messages)."""
    try:
        with open(path, "rb") as f:
            magic = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise click.ClickException(f"cannot read {path}: {exc.strerror or exc}") from None
    if magic != MCAP_MAGIC:
        raise click.ClickException(f"{path} is not an MCAP recording ({'empty' if not magic else 'bad magic'})")


def load_arena_option(name: str | None, param: str = "--arena"):
    """The named arena, or None; an unknown one is a usage error."""
    if not name:
        return None
    from khepera.sim.arena import load_arena

    try:
        return load_arena(name)
    except (FileNotFoundError, ValueError, KeyError, TypeError) as exc:
        raise click.BadParameter(f"cannot load the arena: {exc}", param_hint=param) from None
