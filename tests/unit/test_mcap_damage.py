"""Damaged recordings: every reader command reads what it can, says so in one line, and exits 1.

A recording (several chunks) gets 8 bytes flipped at one offset at a time, across the
whole file; info, recover, plot (in-process through click's CliRunner) and replay (its
reading and publishing part, with a list standing for zenoh) run on each copy.
"""

from __future__ import annotations

import threading

import pytest
from click.testing import CliRunner

from khepera.tools.record import plots
from khepera.tools.record.reader import Damage, _chunk_messages, iter_messages
from khepera.tools.cli.record_cmds import info, plot, recover, replay_into
from tests.unit.mcap_synth import record, samples

FLIPS = 36  # offsets spread over the file, plus the first and last bytes of each section


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("damage") / "run.mcap"
    record(str(path), samples(40, 20), chunk_size=4096)
    return path


def flipped(data: bytes, offset: int) -> bytes:
    bad = bytearray(data)
    bad[offset:offset + 8] = bytes(b ^ 0xFF for b in bad[offset:offset + 8])
    return bytes(bad)


def offsets(data: bytes) -> list[int]:
    spread = [8 + k * (len(data) - 16) // FLIPS for k in range(FLIPS)]
    return sorted(set(spread + [0, 8, len(data) - 16, len(data) - 8]))


def largest_chunk(path) -> int:
    """Messages in the largest chunk: what one flip inside a chunk may cost."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        size = f.seek(0, 2)
        return max(len(_chunk_messages(f, c, size, Damage())) for c in summary.chunk_indexes)


def one_error_line(result) -> bool:
    lines = [line for line in result.output.splitlines() if line.startswith("Error:")]
    return result.exit_code == 1 and len(lines) == 1 and "Traceback" not in result.output


def test_sound_file_reads_whole_with_exit_0(recording, tmp_path):
    runner = CliRunner()
    assert runner.invoke(info, [str(recording)]).exit_code == 0
    assert runner.invoke(recover, [str(recording), str(tmp_path / "r.mcap")]).exit_code == 0
    damage = Damage()
    assert len(list(iter_messages(str(recording), damage=damage))) == 60 * 5 + 6 and not damage


def test_every_reader_reports_every_flip_in_one_line(recording, tmp_path, monkeypatch):
    monkeypatch.setattr(plots, "_save", lambda fig, path: (plots._plt().close(fig), path)[1])  # no PNG encoding
    data = recording.read_bytes()
    total = len(list(iter_messages(str(recording))))
    budget = largest_chunk(recording)
    runner = CliRunner()
    bad = tmp_path / "bad.mcap"
    for offset in offsets(data):
        bad.write_bytes(flipped(data, offset))
        for name, args in (("info", [str(bad)]), ("recover", [str(bad), str(tmp_path / "r.mcap")]),
                           ("plot", [str(bad), "-o", str(tmp_path / "plots")])):
            result = runner.invoke({"info": info, "recover": recover, "plot": plot}[name], args)
            assert one_error_line(result), (name, offset, result.output, result.exception)
        damage, sent = Damage(), []
        n = replay_into(lambda key, wire, schema=None: sent.append(key), str(bad), None, 1e9, False,
                        threading.Event(), damage)
        assert damage and n == len(sent), offset
        if offset > 8:  # past the header: everything but (at most) the damaged chunk is read
            assert n >= total - budget, (offset, n, total, budget)


def test_damaged_file_still_gives_its_plots(recording, tmp_path):
    data = recording.read_bytes()
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(flipped(data, len(data) // 3))
    result = CliRunner().invoke(plot, [str(bad), "-o", str(tmp_path / "plots")])
    assert one_error_line(result) and "is damaged" in result.output
    assert len(list((tmp_path / "plots").glob("*.png"))) == 4
