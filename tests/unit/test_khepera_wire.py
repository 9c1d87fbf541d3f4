"""The Khepera serial codec against recorded replies, framing and garbage."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from khepera.services.robot.wire import (
    EOL, MAX_LINE, LineBuffer, WireError, encode_command, is_error_reply, parse_reply,
)


# --- commands -------------------------------------------------------------

def test_commands_end_with_a_single_lf():
    assert EOL == b"\n"
    assert encode_command("B") == b"B\n"
    assert encode_command("N") == b"N\n"
    assert encode_command("D", 5, -5) == b"D,5,-5\n"
    assert encode_command("D", 0, 0) == b"D,0,0\n"
    assert encode_command("G", 0, -(2**31)) == b"G,0,-2147483648\n"


def test_the_terminator_can_be_changed_for_a_cr_robot():
    assert encode_command("D", 1, 2, eol=b"\r") == b"D,1,2\r"


@pytest.mark.parametrize(
    "letter, args",
    [("d", (1, 1)), ("DD", ()), ("", ()), ("D", (1,)), ("D", (1, 2, 3)), ("D", (128, 0)), ("D", (0, -128)),
     ("D", (1.0, 2)), ("D", (True, 0)), ("L", (2, 0)), ("N", (1,))],
)
def test_bad_commands_are_refused(letter, args):
    with pytest.raises(WireError):
        encode_command(letter, *args)


# --- replies ---------------------------------------------------------------

RECORDED = [
    ("N", b"n,12,0,3,1023,45,7,150,36\r\n", (12, 0, 3, 1023, 45, 7, 150, 36)),
    ("H", b"h,100,-200\r\n", (100, -200)),
    ("H", b"h,2147483647,-2147483648\r\n", (2**31 - 1, -(2**31))),
    ("E", b"e,-3,10\r\n", (-3, 10)),
    ("B", b"b,5.02,5.01\r\n", ("5.02", "5.01")),
    ("B", b"b,5.01,5.00", ("5.01", "5.00")),
    ("D", b"d\r\n", ()),
    ("D", b"d", ()),
    ("O", b"o,500,498,480,460,500,499,500,500\r\n", (500, 498, 480, 460, 500, 499, 500, 500)),
    ("I", b"i,512\r\n", (512,)),
    ("K", b"k,0,1,-5,1,1,3\r\n", (0, 1, -5, 1, 1, 3)),
]


@pytest.mark.parametrize("letter, line, values", RECORDED)
def test_recorded_replies_parse(letter, line, values):
    assert parse_reply(letter, line) == values


BAD = [
    ("N", b"n,12,0,3,1023,45,7,150\r\n"),  # 7 values
    ("N", b"n,12,0,3,1023,45,7,150,36,1\r\n"),  # 9 values
    ("N", b"n,12,0,3,1024,45,7,150,36\r\n"),  # out of range
    ("N", b"n,12,0,3,-1,45,7,150,36\r\n"),
    ("N", b"n,12,0,3,1x,45,7,150,36\r\n"),  # garbled digit
    ("N", b"n,12,0,3,,45,7,150,36\r\n"),  # empty field
    ("N", b"h,100,-200\r\n"),  # reply to another command (late)
    ("N", b"n12,0\r\n"),
    ("N", b"\r\n"),
    ("N", b"\xff\xfe\x00"),
    ("H", b"h,100\r\n"),  # cut
    ("H", b"h,100,-200,5\r\n"),
    ("H", b"h,2147483648,0\r\n"),  # beyond int32
    ("H", b"h,1_000,0\r\n"),
    ("H", b"H,100,-200\r\n"),  # echo, not a reply
    ("D", b"d,1\r\n"),
    ("D", b"n,1,2,3,4,5,6,7,8\r\n"),
    ("B", b"b,5.02\r\n"),
    ("B", b"b,5.02,5.01,x\r\n"),
    ("B", b"b,5.02,\xff\r\n"),
    ("B", b"b,5.02, \r\n"),
]


@pytest.mark.parametrize("letter, line", BAD)
def test_bad_replies_raise_wire_error(letter, line):
    with pytest.raises(WireError):
        parse_reply(letter, line)


@pytest.mark.parametrize(
    "line", [b"z,Protocol error\r\n", b"z,Protocol error.\r\n", b"Command not found\r\n", b"unrecognized command: Q\r\n"],
)
def test_error_replies_raise_wire_error(line):
    assert is_error_reply(line)
    with pytest.raises(WireError, match="error reply"):
        parse_reply("D", line)


def test_wire_error_names_the_line():
    with pytest.raises(WireError) as info:
        parse_reply("N", b"n,1,2")
    assert info.value.line == b"n,1,2"
    assert "n,1,2" in str(info.value)


@given(st.binary(max_size=80))
def test_any_bytes_parse_or_raise_wire_error(data):
    for letter in "BDHNE":
        try:
            parse_reply(letter, data)
        except WireError:
            pass


# --- framing ----------------------------------------------------------------

def test_complete_crlf_lines_are_returned_without_terminator():
    buf = LineBuffer()
    assert buf.feed(b"d\r\nh,1,2\r\n") == [b"d", b"h,1,2"]
    assert buf.pending == 0


def test_partial_lines_wait_for_their_end():
    buf = LineBuffer()
    assert buf.feed(b"n,1,2") == []
    assert buf.pending == 5
    assert buf.feed(b",3\r") == []
    assert buf.feed(b"\nh,") == [b"n,1,2,3"]
    assert buf.feed(b"5,6\r\n") == [b"h,5,6"]


def test_byte_by_byte_feed():
    buf = LineBuffer()
    out = []
    for b in b"b,5.02,5.01\r\nd\r\n":
        out += buf.feed(bytes([b]))
    assert out == [b"b,5.02,5.01", b"d"]


def test_bare_lf_also_ends_a_line():
    assert LineBuffer().feed(b"d\n") == [b"d"]


def test_garbage_without_newline_cannot_grow_memory():
    buf = LineBuffer(max_line=32)
    for _ in range(1000):
        assert buf.feed(b"\x00garbage" * 10) == []
        assert buf.pending <= 33
    assert buf.overflows == 1
    # the rest of the over-long line is dropped up to its LF, then framing resumes
    assert buf.feed(b"tail\r\nd\r\n") == [b"d"]
    assert buf.overflows == 1


def test_over_long_complete_line_is_dropped_and_counted():
    buf = LineBuffer(max_line=16)
    assert buf.feed(b"x" * 40 + b"\r\nh,1,2\r\n") == [b"h,1,2"]
    assert buf.overflows == 1


def test_longest_real_reply_fits():
    line = b"n," + b",".join([b"1023"] * 8)
    assert len(line) < MAX_LINE
    assert LineBuffer().feed(line + b"\r\n") == [line]


def test_clear_forgets_a_cut_line():
    buf = LineBuffer()
    buf.feed(b"n,1,2,")
    buf.clear()
    assert buf.pending == 0
    assert buf.feed(b"d\r\n") == [b"d"]


@given(st.lists(st.binary(max_size=50), max_size=30))
def test_framing_is_independent_of_chunking(chunks):
    data = b"".join(chunks)
    whole = LineBuffer(max_line=1000).feed(data)
    buf = LineBuffer(max_line=1000)
    pieces = []
    for c in chunks:
        pieces += buf.feed(c)
    assert pieces == whole
    assert all(b"\n" not in line for line in pieces)
