"""Which files ``srv/save`` and ``srv/load`` may touch: plain file names inside the learner's map directory.

A request names a file, never a path: no directory part, no absolute path, no
``..``, no NUL byte, and the name must not lead out of the directory through a
symbolic link. The map directory is ``--map-dir``, else the directory of
``--map``; without either, a request may only use the ``--map`` file itself
(an empty name). Saving writes a temporary file and renames it over the name,
so a link planted after the check is replaced, not followed.
"""

from __future__ import annotations

import os

from khepera.services.node.core import ServiceError


def map_dir_of(map_dir: str, map_path: str) -> str:
    """The directory requests may use: ``map_dir``, else the one holding ``map_path`` ('' for none)."""
    if map_dir:
        return map_dir
    return os.path.dirname(os.path.abspath(map_path)) if map_path else ""


def check_map_name(name: str) -> None:
    """ServiceError unless ``name`` is a plain file name."""
    if "\0" in name:
        raise ServiceError("a map name may not contain a NUL byte")
    if os.path.isabs(name):
        raise ServiceError(f"absolute paths are refused ({name!r}): give a file name inside the map directory")
    if "/" in name or "\\" in name or name in (".", ".."):
        raise ServiceError(f"{name!r} is not a file name: no directories, no '..'; the file goes in the map directory")


def resolve_map_file(name: str, map_dir: str) -> str:
    """The path of file ``name`` in ``map_dir``; ServiceError saying why it is refused."""
    check_map_name(name)
    if not map_dir:
        raise ServiceError("no map directory: start the learner with --map FILE or --map-dir DIR")
    root = os.path.realpath(map_dir)
    path = os.path.join(map_dir, name)
    if os.path.dirname(os.path.realpath(path)) != root:
        raise ServiceError(f"{name!r} leads outside the map directory (a symbolic link)")
    return path
