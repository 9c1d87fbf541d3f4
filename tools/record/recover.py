"""``khepera recover``: rebuild a finished, indexed MCAP file from one a crash left unfinished.

Everything up to the break is kept: schemas, channels, messages, metadata and
attachments, in file order. The chunk that was open when the writer died is
lost (the recorder flushes every second, so that is about a second).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from khepera.protocol.errors import KheperaError
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from khepera.tools.record.reader import Damage, Scan


class RecoverError(KheperaError):
    """The input is not an MCAP file, or the output cannot be written."""


@dataclass(frozen=True)
class RecoverReport:
    messages: int
    channels: int
    schemas: int
    metadata: int
    truncated: bool  # the input ended inside a record (a crash), not with a footer
    finished: bool = False  # the input already had a footer
    error: str = ""  # what stopped the read, if it stopped early
    attachments: int = 0

    def format(self) -> str:
        state = "finished file" if self.finished else "cut off by a crash" if self.truncated else "no footer"
        return (f"recovered {self.messages} messages on {self.channels} channels ({self.schemas} schemas, "
                f"{self.metadata} metadata records, {self.attachments} attachments); input: {state}"
                + (f" ({self.error})" if self.error else ""))


class _Copier:
    """Writes the records of a scan to a new file, renumbering schema and channel ids."""

    def __init__(self, writer: Writer):
        self.w = writer
        self.schemas: dict[int, int] = {0: 0}
        self.channels: dict[int, int] = {}
        self.counts = {"messages": 0, "metadata": 0, "attachments": 0}

    def add(self, r: object) -> None:
        if isinstance(r, Schema):
            self.schemas[r.id] = self.w.register_schema(r.name, r.encoding, r.data)
        elif isinstance(r, Channel) and r.schema_id in self.schemas:
            self.channels[r.id] = self.w.register_channel(r.topic, r.message_encoding, self.schemas[r.schema_id],
                                                          r.metadata)
        elif isinstance(r, Message) and r.channel_id in self.channels:
            self.w.add_message(self.channels[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence)
            self.counts["messages"] += 1
        elif isinstance(r, Metadata):
            self.w.add_metadata(r.name, r.metadata)
            self.counts["metadata"] += 1
        elif isinstance(r, Attachment):
            self.w.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
            self.counts["attachments"] += 1


def recover(in_path: str, out_path: str, damage: Damage | None = None) -> RecoverReport:
    """Copy what is readable of ``in_path`` into a finished file ``out_path``.

    A chunk that does not decode is skipped and noted in ``damage``; the copy goes on after it.
    """
    if os.path.abspath(in_path) == os.path.abspath(out_path):
        raise RecoverError("the output must be a different file from the input")
    try:
        src = open(in_path, "rb")
    except OSError as exc:
        raise RecoverError(f"cannot read {in_path}: {exc.strerror or exc}") from None
    with src:
        scan = Scan(src, damage)
        records = iter(scan)
        header = next(records, None)
        if not isinstance(header, Header):
            raise RecoverError(f"{in_path} is not an MCAP file ({scan.error or 'no header'})")
        try:
            with open(out_path, "wb") as dst:
                copier = _copy(header, records, dst)
        except OSError as exc:
            raise RecoverError(f"cannot write {out_path}: {exc.strerror or exc}") from None
    c = copier.counts
    return RecoverReport(c["messages"], len(copier.channels), len(copier.schemas) - 1, c["metadata"],
                         scan.truncated, scan.finished, scan.error, c["attachments"])


def _copy(header: Header, records: object, dst: object) -> _Copier:
    writer = Writer(dst, compression=CompressionType.ZSTD)
    writer.start(profile=header.profile, library=header.library)
    copier = _Copier(writer)
    for r in records:
        copier.add(r)
    writer.finish()
    return copier
