"""SIGINT / SIGTERM stop a service even when the Python-level handler never acts on them.

CPython runs Python-level signal handlers only in the main thread; the C-level handler, in whichever thread
the kernel picked, also writes the signal's number to the wakeup pipe that ``install_stop_handlers`` watches.
Each case runs in its own interpreter, so the test process's own signal handling is left alone.
"""

import subprocess
import sys

import pytest

SCRIPT = r"""
import os, signal, sys, threading
from khepera.services.node.runtime import install_stop_handlers

stop = threading.Event()
mode = sys.argv[1]
if mode != "control":
    install_stop_handlers(stop)
if mode != "python":
    # a Python-level handler that does nothing: only the wakeup path can set the event
    signal.signal(signal.SIGTERM, lambda *_: None)
os.kill(os.getpid(), signal.SIGTERM if mode != "sigint" else signal.SIGINT)
print("set" if stop.wait(float(sys.argv[2])) else "unset", flush=True)
"""


def _run(mode: str, wait: float) -> str:
    out = subprocess.run([sys.executable, "-c", SCRIPT, mode, str(wait)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_the_wakeup_pipe_sets_the_stop_event_when_the_python_handler_does_not():
    assert _run("wakeup", 30.0) == "set"


def test_control_without_the_wakeup_pipe_the_same_signal_leaves_the_event_unset():
    assert _run("control", 1.0) == "unset"


@pytest.mark.parametrize("mode", ["python", "sigint"])
def test_the_python_handler_still_sets_it(mode):
    assert _run(mode, 30.0) == "set"


def test_the_launchers_grace_outlasts_a_publish_blocked_on_a_congested_link():
    """A service stopped while a blocking publish waits on a congested link gets that publish back after zenoh's
    wait_before_close; the launcher's SIGKILL must come later, or the driver dies before its D,0,0. The constant
    is zenoh's own default (the control: the value read from zenoh's default config)."""
    import json

    import zenoh

    from khepera.services.node.zconfig import BLOCK_WAIT_BEFORE_CLOSE
    from khepera.tools.launcher import STOP_GRACE

    key = "transport/link/tx/queue/congestion_control/block/wait_before_close"
    assert json.loads(zenoh.Config().get_json(key)) / 1e6 == BLOCK_WAIT_BEFORE_CLOSE  # [us] in zenoh's config
    assert STOP_GRACE >= BLOCK_WAIT_BEFORE_CLOSE + 2.0
