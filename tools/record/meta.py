"""Metadata records of a recording: the run, the versions of everything, as string maps."""

from __future__ import annotations

import json
import platform
import sys
from importlib import metadata as importlib_metadata
from typing import Any

PACKAGES = ("khepera-somq", "eclipse-zenoh", "mcap", "msgpack", "numpy", "zstandard")


def strings(data: dict[str, Any]) -> dict[str, str]:
    """A metadata map: strings as they are, lists and maps as json, the rest through str()."""
    return {str(k): v if isinstance(v, str) else json.dumps(v) if isinstance(v, (dict, list)) else str(v)
            for k, v in data.items()}


def versions() -> dict[str, str]:
    """Python, platform and package versions for the file metadata."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in PACKAGES:
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def standard_metadata(robot: str, argv: list[str], **run: Any) -> dict[str, dict[str, str]]:
    """``run`` (robot, command line, e.g. arena=...) and ``versions`` metadata records."""
    return {"run": strings({"robot": robot, "command": " ".join(argv), **run}), "versions": versions()}
