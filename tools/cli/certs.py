"""The shipped zenoh security configs (``tools/zenoh/``) and the test-certificate maker, from Python.

``make_test_certs(dir)`` runs ``tools/zenoh/make-test-certs.sh`` (openssl): a test
CA, one certificate + key per identity (CN = identity), ``users.txt`` with random
passwords, ``router.json5`` and one ``<identity>.json5`` client config each, all
with absolute paths into ``dir``. See docs/multihost.md.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ZENOH_DIR = Path(__file__).resolve().parent.parent / "zenoh"
SCRIPT = ZENOH_DIR / "make-test-certs.sh"
IDENTITIES = ("router", "learner", "driver", "sim", "odometry", "obstacles", "goals", "recorder", "operator")


def shipped_config(name: str) -> Path:
    """A shipped config by file name, e.g. ``router-tls.json5``."""
    path = ZENOH_DIR / name
    if not path.is_file():
        raise FileNotFoundError(f"no shipped zenoh config {name!r} in {ZENOH_DIR}")
    return path


def make_test_certs(directory: str | os.PathLike, identities: tuple[str, ...] = IDENTITIES,
                    router_names: tuple[str, ...] = ()) -> Path:
    """Certificates and configs for ``identities`` in ``directory``; ``router_names`` like ``"IP:10.0.0.2"``."""
    env = {**os.environ, "ROUTER_NAMES": ",".join(router_names)}
    done = subprocess.run(["sh", str(SCRIPT), str(directory), *identities], env=env, capture_output=True,
                          text=True, timeout=60)
    if done.returncode != 0:
        raise RuntimeError(f"{SCRIPT.name} failed ({done.returncode}): {done.stderr.strip()}")
    return Path(directory).resolve()


def passwords(directory: str | os.PathLike) -> dict[str, str]:
    """``users.txt`` of a certificate directory as {user: password}."""
    lines = (Path(directory) / "users.txt").read_text().splitlines()
    return dict(line.split(":", 1) for line in lines if ":" in line)
