"""Recording a real stack: both encodings read back without gaps, SIGKILL + recover, replay into echo, plots."""

from __future__ import annotations

import json
import signal
import time

import pytest
from mcap.reader import make_reader

from khepera import protocol as P
from khepera.services.node.runtime import Bus
from khepera.services.node.zconfig import ZenohOptions
from khepera.tools.record.info import info
from khepera.tools.record.reader import iter_messages
from tests.integration.conftest import Proc, start_router, wait_for_subscriber, wait_until

pytestmark = pytest.mark.integration
LOSS_BOUND_NS = 2_000_000_000  # [ns] a SIGKILLed recorder loses at most its 1 s flush period + 1 s of backlog


def _summary(path):
    with open(path, "rb") as f:
        return make_reader(f).get_summary()


def test_record_recover_replay_plot(tmp_path, spawn, router):
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    spawn("sim", "--realtime", "--rate", "50", "--arena", "open")
    spawn("odometry")
    spawn("obstacles")
    recorders = [spawn("record", str(a), "--msgpack", "--arena", "open", "--name", "rec-a"),
                 spawn("record", str(b), "--json", "--name", "rec-b")]
    killed = spawn("record", str(c), "--name", "rec-c")
    with Bus(ZenohOptions(connect=(router,))) as bus:
        assert wait_until(lambda: len(bus.alive_services(timeout=0.5)) == 6, 20.0)
        for i in range(60):  # 3 s of wheel commands at 20 Hz
            bus.publish(P.WheelCommand(stamp=time.time(), left=3, right=4, source="test"))
            time.sleep(0.05)
        killed.proc.send_signal(signal.SIGKILL)
        kill_ns = time.time_ns()
        # the stack goes on after the kill: wait for 25 more encoders (0.5 s at 50 Hz), which the others record
        later = []
        bus.subscribe(P.Encoders, lambda m, _k: later.append(m.seq))
        assert wait_until(lambda: len(later) >= 25, 20.0), f"{len(later)} encoders after the kill"
    outs = [r.stop(signal.SIGINT) for r in recorders]
    for path, out in zip((a, b), outs):
        summary = _summary(path)
        assert summary is not None and summary.statistics.message_count > 500, out
        assert info(str(path))["gaps"] == 0, out
        assert "0 missing" in out
    encodings = {ch.message_encoding for ch in _summary(b).channels.values()}
    assert "json" in encodings

    recovered = tmp_path / "c-recovered.mcap"
    code, out = Proc(["recover", str(c), str(recovered)]).wait()
    assert code == 0, out
    saved = sum(1 for _ in iter_messages(str(recovered)))
    # the writer flushes every 1 s; a loaded machine adds the recorder's own backlog (up to 1.45 s seen under a
    # CPU hog on 2 cores), so the claim is: what rec-a holds from 2 s before the kill on, rec-c kept
    expected = sum(1 for t, *_ in iter_messages(str(a)) if t < kill_ns - LOSS_BOUND_NS)
    assert saved >= expected > 100, f"recovered {saved}, {expected} were older than {LOSS_BOUND_NS / 1e9} s before the kill"

    replay_router, other = start_router()
    try:
        echo = Proc(["echo", "--connect", other, "sensors/encoders", "--json", "--count", "5"])
        with Bus(ZenohOptions(connect=(other,))) as bus:
            assert wait_for_subscriber(bus, P.key(P.Encoders)), echo.stop()  # the echo listens
        replayer = Proc(["replay", "--connect", other, str(a), "--keys", "khepera/*/sensors/encoders", "--rate", "5"])
        code, out = echo.wait(timeout=30)
        replayer.stop()
    finally:
        replay_router.stop()
    assert code == 0, out
    echoed = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    original = {m["seq"]: m for m in (P.to_dict(P.decode(P.Encoders, p)) for _, k, _, _, p in
                                       iter_messages(str(a), ["khepera/*/sensors/encoders"]))}
    for e in echoed:
        assert {k: v for k, v in e.items() if k != "key"} == original[e["seq"]]

    code, out = Proc(["plot", str(a), "-o", str(tmp_path / "plots")]).wait(timeout=60)
    assert code == 0, out
    pngs = sorted((tmp_path / "plots").glob("*.png"))
    assert {p.name for p in pngs} >= {"trajectory.png", "proximity.png"} and all(p.stat().st_size > 10_000 for p in pngs)


def test_record_never_destroys_an_existing_file(tmp_path, router):
    """A recorder that cannot connect leaves OUT untouched; one that connects first moves OUT aside."""
    keep = tmp_path / "keep.mcap"
    keep.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 40)  # stands for an earlier recording
    original = keep.read_bytes()
    code, out = Proc(["record", str(keep), "--duration", "5"], env={"KHEPERA_CONNECT": "tcp/127.0.0.1:1"}).wait(60)
    assert code == 1 and "cannot open a zenoh session" in out, out
    assert keep.read_bytes() == original and sorted(p.name for p in tmp_path.iterdir()) == ["keep.mcap"]
    code, out = Proc(["record", "--connect", router, str(keep), "--duration", "1"]).wait(60)  # positive control
    assert code == 0, out
    assert (tmp_path / "keep.1.mcap").read_bytes() == original
    assert _summary(keep) is not None  # a new, finished recording in its place


def test_replay_of_a_damaged_file_replays_what_reads_and_exits_1(tmp_path, router):
    from tests.unit.mcap_synth import record, samples
    from tests.unit.test_mcap_damage import flipped

    path = tmp_path / "run.mcap"
    record(str(path), samples(40, 20), chunk_size=4096)
    data = path.read_bytes()
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(flipped(data, len(data) // 2))
    code, out = Proc(["replay", "--connect", router, str(bad), "--rate", "1000"]).wait(60)
    errors = [line for line in out.splitlines() if line.startswith("Error:")]
    assert code == 1 and len(errors) == 1 and "is damaged" in errors[0] and "Traceback" not in out, out
    replayed = int(out.split("replayed ")[1].split()[0])
    assert 0 < replayed <= len(list(iter_messages(str(path))))
