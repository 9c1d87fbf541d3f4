"""A recorder process killed with SIGKILL leaves a file that recovers to all it had flushed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from mcap.reader import make_reader

from khepera.tools.record.recover import recover

pytestmark = pytest.mark.integration

# Records synthetic Proximity samples (seq 0, 1, 2, ...) forever, printing the saved count after each flush.
WRITER = """
import sys, time
from khepera.protocol import Proximity, encode, key
from khepera.tools.record.writer import Recorder
rec = Recorder(sys.argv[1], metadata={"run": {"robot": "k1"}}, flush_period=0.2)
seq, saved = 0, 0
while True:
    rec.on_sample(key(Proximity), encode(Proximity(stamp=time.time(), seq=seq, values=(seq % 1024,) * 8)),
                  Proximity.SCHEMA)
    seq += 1
    if rec.saved != saved:
        saved = rec.saved
        print(saved, flush=True)
    time.sleep(0.001)
"""


def test_sigkilled_recorder_file_recovers(tmp_path):
    path = str(tmp_path / "killed.mcap")
    proc = subprocess.Popen([sys.executable, "-c", WRITER, path], stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    flushed = 0
    try:
        for line in proc.stdout:  # wait for a few flushes: the loop ends at the kill below
            flushed = int(line)
            if flushed >= 300:
                break
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    assert flushed >= 300, "the writer never reported a flush"
    report = recover(path, str(tmp_path / "fixed.mcap"))
    assert report.truncated and report.messages >= flushed
    with open(tmp_path / "fixed.mcap", "rb") as f:
        seqs = [m.sequence for _, _, m in make_reader(f).iter_messages()]
    assert seqs == list(range(len(seqs)))  # nothing missing before the break
