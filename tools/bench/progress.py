"""Progress of a long bench, in runs: a bar on a terminal, a status line every ``period`` seconds otherwise."""

from __future__ import annotations

import sys
import time

import click


class Progress:
    """``update(n)`` after each finished run; ``close()`` at the end. ``enabled=False`` prints nothing."""

    def __init__(self, total: int, label: str = "bench", enabled: bool = True, period: float = 15.0,
                 stream=None):
        self.total, self.label, self.period = total, label, period
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.done, self.t0, self._last = 0, time.monotonic(), time.monotonic()
        self.bar = None
        if enabled and self.stream.isatty():
            self.bar = click.progressbar(length=total, label=label, file=self.stream, show_pos=True, show_eta=True,
                                         item_show_func=lambda _: "runs")
            self.bar.__enter__()

    def line(self) -> str:
        elapsed = time.monotonic() - self.t0
        left = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        return f"{self.label}: {self.done}/{self.total} runs, {elapsed:.0f} s elapsed, ~{left:.0f} s left"

    def update(self, n: int = 1) -> None:
        self.done += n
        if self.bar is not None:
            self.bar.update(n)
        elif self.enabled and (time.monotonic() - self._last >= self.period or self.done == self.total):
            self._last = time.monotonic()
            click.echo(self.line(), file=self.stream)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)
            self.bar = None
