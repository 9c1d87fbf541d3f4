"""Saving and loading SOM-Q maps: numpy ``.npz``, atomic write, full validation before use.

The file holds a JSON header (format version, configuration name, fingerprint
and options, bounds, rng state) and the arrays (weights, visits, near hits,
transition links, active mask), plus, for the ``somq`` learner, its action
prototypes, their utilities and counts and the stored segments
(``EXTRA_ARRAYS`` of the learner class; format version 2, which also reads
version-1 maps of the configurations without extra arrays). ``load_map`` validates everything into local
variables first and only then builds the learner, so a bad file never leaves
a half-loaded map behind.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
import zipfile

import numpy as np
from khepera.protocol.errors import KheperaError

from khepera.services.somq.config import SomQConfig

FORMAT = "khepera-somq-map"
VERSION = 2
READS = (1, 2)  # version 1: the same file without extra arrays
ARRAYS = ("weights", "visits", "near_hits", "links", "active")


def _extra(learner_or_cls) -> tuple[str, ...]:
    return tuple(getattr(learner_or_cls, "EXTRA_ARRAYS", ()))


class MapFileError(KheperaError):
    """A map file that cannot be used: unreadable, corrupt, or from another configuration."""


def save_map(learner, path) -> None:
    path = os.fspath(path)
    header = {
        "format": FORMAT, "version": VERSION,
        "config_name": learner.config.name, "fingerprint": learner.config.fingerprint(),
        "config": learner.config.to_dict(), "bounds": list(learner.bounds),
        "rng": learner.rng.bit_generator.state,
    }
    buf = io.BytesIO()
    keys = ARRAYS + _extra(learner)
    np.savez(buf, header=np.array(json.dumps(header)), **{k: getattr(learner, k) for k in keys})
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".somq-", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(buf.getvalue())
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _read(path) -> tuple[dict, dict]:
    try:
        with np.load(os.fspath(path), allow_pickle=False) as z:
            missing = {"header", *ARRAYS} - set(z.files)
            if missing:
                raise MapFileError(f"{path}: not a SOM-Q map (missing {sorted(missing)})")
            header = json.loads(str(z["header"]))
            arrays = {k: z[k] for k in z.files if k != "header"}
    except MapFileError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, KeyError, EOFError, json.JSONDecodeError) as exc:
        raise MapFileError(f"{path}: unreadable map file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise MapFileError(f"{path}: not a SOM-Q map file")
    if header.get("version") not in READS:
        raise MapFileError(f"{path}: map format version {header.get('version')!r}, this build reads {READS}")
    return header, arrays


def _config_of(path, header: dict, config: SomQConfig | None) -> SomQConfig:
    stored = header.get("fingerprint")
    if config is None:
        try:
            config = SomQConfig(**header["config"])
        except (TypeError, ValueError, KeyError) as exc:
            raise MapFileError(f"{path}: stored configuration is not valid here ({exc})") from exc
    if config.fingerprint() != stored:
        raise MapFileError(
            f"{path}: map was learnt with configuration {header.get('config_name')!r} (fingerprint {stored}), "
            f"not {config.name!r} (fingerprint {config.fingerprint()}); refusing to load it"
        )
    return config


def _check_arrays(path, arrays: dict, n: int) -> None:
    shapes = {"weights": (n, 9), "visits": (n,), "near_hits": (n,), "links": (n, n), "active": (n,)}
    for key, shape in shapes.items():
        if arrays[key].shape != shape:
            raise MapFileError(f"{path}: {key} has shape {arrays[key].shape}, expected {shape}")
    if not np.isfinite(arrays["weights"]).all():
        raise MapFileError(f"{path}: weights contain NaN or infinity")
    if arrays["active"].dtype != bool:
        raise MapFileError(f"{path}: active mask is not boolean")
    for key in ("visits", "links"):
        if arrays[key].dtype.kind not in "iu" or (arrays[key] < 0).any():
            raise MapFileError(f"{path}: {key} must be non-negative integers")
    if not np.isfinite(arrays["near_hits"]).all() or (arrays["near_hits"] < 0).any():
        raise MapFileError(f"{path}: near_hits must be finite and non-negative")


def _check_extra(path, arrays: dict, fresh) -> None:
    """The learner's extra arrays: present, with the fresh learner's shapes and dtype kinds, finite."""
    for key in _extra(fresh):
        want = getattr(fresh, key)
        got = arrays.get(key)
        if got is None:
            raise MapFileError(f"{path}: not a map of {fresh.config.name!r} (missing {key})")
        if got.shape != want.shape or got.dtype.kind != want.dtype.kind:
            raise MapFileError(f"{path}: {key} has shape {got.shape} ({got.dtype}), expected {want.shape} "
                               f"({want.dtype})")
        if got.dtype.kind == "f" and not np.isfinite(got).all():
            raise MapFileError(f"{path}: {key} contains NaN or infinity")
        if got.dtype.kind in "iu" and (got < 0).any():
            raise MapFileError(f"{path}: {key} must be non-negative")


def load_map(cls, path, config: SomQConfig | None = None):
    header, arrays = _read(path)
    config = _config_of(path, header, config)
    _check_arrays(path, arrays, config.size)
    try:
        bounds = tuple(float(b) for b in header["bounds"])
        learner = cls(config, seed=0, bounds=bounds)
        learner.rng.bit_generator.state = header["rng"]
    except (KeyError, TypeError, ValueError) as exc:
        raise MapFileError(f"{path}: bad header ({exc})") from exc
    _check_extra(path, arrays, learner)
    for key in ARRAYS + _extra(learner):
        setattr(learner, key, arrays[key].astype(getattr(learner, key).dtype))
    learner.refresh_active()
    learner.reset_episode()
    return learner
