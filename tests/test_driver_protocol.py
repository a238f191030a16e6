"""Khepera II protocol (pure) and the request/retry client over a real pty to the emulator core."""

import math
import os

import pytest

from khepera_protocol.protocol import (
    COMMANDS,
    Client,
    EchoMismatch,
    ErrorReply,
    GarbageReply,
    LinkError,
    RequestFailed,
    encode_command,
    encode_error,
    encode_reply,
    parse_command,
    parse_reply,
)
from khepera_driver.transport import SerialTransport, bits_per_byte
from khepera_sim.emulator import FaultConfig

from emulator_rig import emulator_fixture  # noqa: F401  (the shared pty fixture `emulator`)


# --- encoding -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "letter,args,line",
    [
        ("A", (3800, 800, 100), b"A,3800,800,100\n"),
        ("B", (), b"B\n"),
        ("C", (-500, 1200), b"C,-500,1200\n"),
        ("D", (5, -5), b"D,5,-5\n"),
        ("E", (), b"E\n"),
        ("F", (3000, 20, 4000), b"F,3000,20,4000\n"),
        ("G", (0, 0), b"G,0,0\n"),
        ("H", (), b"H\n"),
        ("I", (2,), b"I,2\n"),
        ("J", (20, 64, 20, 64), b"J,20,64,20,64\n"),
        ("K", (), b"K\n"),
        ("L", (1, 2), b"L,1,2\n"),
        ("N", (), b"N\n"),
        ("O", (), b"O\n"),
        ("P", (-255, 255), b"P,-255,255\n"),
        ("R", (7,), b"R,7\n"),
        ("T", (1, "B"), b"T,1,B\n"),
        ("W", (200, 7), b"W,200,7\n"),
    ],
)
def test_every_command_encodes_and_the_robot_side_parses_it_back(letter, args, line):
    assert encode_command(letter, *args) == line
    assert parse_command(line) == (letter, args)


def test_every_command_of_the_table_is_covered():
    assert set(COMMANDS) == set("ABCDEFGHIJKLNOPRTW")


@pytest.mark.parametrize(
    "args,words",
    [
        ((128, 0), r"left must be in \[-127, 127\]"),
        ((math.nan, 0), "finite integer"),
        ((math.inf, 0), "finite integer"),
        ((2.5, 0), "finite integer"),
        (("x", 0), "must be an integer"),
        ((True, 0), "must be an integer"),
        ((1,), "takes 2 argument"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(args, words):
    with pytest.raises(ValueError, match=words):
        encode_command("D", *args)


def test_unknown_command_letter_is_refused():
    with pytest.raises(ValueError, match="unknown Khepera II command 'X'"):
        encode_command("X")


def test_integral_floats_are_accepted_as_integers():
    assert encode_command("D", 5.0, -3.0) == b"D,5,-3\n"


# --- replies ------------------------------------------------------------------------
def test_replies_parse_to_numbers():
    assert parse_reply(b"n,1,2,3,4,5,6,7,1023\r\n", "N") == (1, 2, 3, 4, 5, 6, 7, 1023)
    assert parse_reply(b"h,-2147483648,2147483647\r\n", "H") == (-2147483648, 2147483647)
    assert parse_reply(b"b,5.02,5.01\r\n", "B") == ("5.02", "5.01")
    assert parse_reply(b"d\r\n", "D") == ()
    assert parse_reply(b"d\n", "D") == ()  # LF alone is accepted too
    assert parse_reply(b"t,1,b,3\r\n", "T") == (1, "b,3")


@pytest.mark.parametrize(
    "line,exc,words",
    [
        (b"n,1,2,3\r\n", GarbageReply, "3 field"),
        (b"n,1,2,3,4,5,6,7,2000\r\n", GarbageReply, "out of range"),
        (b"n,1,2,3,4,x,6,7,8\r\n", GarbageReply, "not an integer"),
        (b"\xff\x13n,1\r\n", GarbageReply, "non-printable"),
        (b"\r\n", GarbageReply, "empty"),
        (b"d\r\n", EchoMismatch, "expected a reply starting with 'n', got 'd'"),
        (b"z,Command not found\r\n", ErrorReply, "error line"),
        (b"Protocol error\r\n", ErrorReply, "error line"),
        (b"NNN\r\n", GarbageReply, "does not start with 'n'"),
    ],
)
def test_bad_replies_raise_the_right_error(line, exc, words):
    with pytest.raises(exc, match=words):
        parse_reply(line, "N")


def test_robot_side_encoding_round_trips():
    assert encode_reply("N", *range(8)) == b"n,0,1,2,3,4,5,6,7\r\n"
    assert parse_reply(encode_reply("H", -5, 7), "H") == (-5, 7)
    with pytest.raises(ErrorReply):
        parse_reply(encode_error(), "H")


def test_robot_side_parse_errors():
    with pytest.raises(KeyError):
        parse_command(b"X,1\n")
    with pytest.raises(ValueError, match="in \\[-127, 127\\]"):
        parse_command(b"D,500,0\n")
    with pytest.raises(ValueError, match="takes 2"):
        parse_command(b"D,5\n")
    with pytest.raises(GarbageReply):
        parse_command(b"\xff\xfe\n")


def test_bits_per_byte():
    assert bits_per_byte(8, "N", 2) == 11
    assert bits_per_byte(8, "N", 1) == 10
    assert bits_per_byte(8, "E", 1) == 11


# --- the client over a real pty ---------------------------------------------------------
@pytest.fixture
def client(emulator):
    tr = SerialTransport(emulator.link_path, baud=115200)
    tr.open()
    yield Client(tr, retries=3, reply_timeout_s=0.5)
    tr.close()


def test_client_talks_to_the_emulated_robot(client, emulator):
    assert client.request("B") == ("5.02", "5.01")
    assert client.request("D", 7, -3) == ()
    assert emulator.robot.command() == (7, -3)
    assert client.request("N") == emulator.robot.proximity()
    assert client.request("H") == emulator.robot.encoders()
    assert client.stats.retries == 0 and client.stats.replies == 4


@pytest.mark.parametrize(
    "fault,counter",
    [
        ("drop_rate", "timeouts"),
        ("corrupt_rate", "garbage"),
        ("wrong_echo_rate", "echo_mismatches"),
        ("error_rate", "error_lines"),
    ],
)
def test_client_retries_through_each_fault(client, emulator, fault, counter):
    # A quarter of the replies go wrong (seeded draws: the run repeats exactly); with 5
    # resends the client must still get every answer.
    client.reply_timeout_s, client.retries = 0.1, 5
    emulator.set_faults(FaultConfig(**{fault: 0.25}))
    for _ in range(20):
        assert client.request("H") == emulator.robot.encoders()
    assert getattr(client.stats, counter) > 0
    assert client.stats.retries > 0


def test_garbage_line_before_a_reply_is_skipped_without_a_resend(client, emulator):
    emulator.set_faults(FaultConfig(garbage_rate=1.0))
    assert client.request("N") == emulator.robot.proximity()
    assert client.stats.garbage == 1 and client.stats.retries == 0


def test_late_reply_is_skipped_by_the_next_request(client, emulator):
    client.reply_timeout_s = 0.1
    emulator.set_faults(FaultConfig(delay_rate=1.0, delay_s=0.15))
    # First attempt times out; its late 'n' reply is accepted for the retry (same command).
    assert client.request("N") == emulator.robot.proximity()
    emulator.set_faults(FaultConfig())
    # The retry's own late reply ('n') is still in flight: the next request (H) skips it.
    assert client.request("H") == emulator.robot.encoders()
    assert client.stats.timeouts >= 1


def test_a_robot_that_never_answers_raises_request_failed(client, emulator):
    client.reply_timeout_s = 0.05
    emulator.set_faults(FaultConfig(drop_rate=1.0))
    with pytest.raises(RequestFailed, match="command N: no valid reply after 4 attempt"):
        client.request("N")
    assert client.stats.failed_requests == 1 and client.stats.timeouts == 4


def test_unknown_command_gets_an_error_line(client, emulator):
    client.transport.write(b"X\n")
    assert client.transport.read_line(1.0) == b"z,Command not found\r\n"
    client.transport.write(b"D,900,0\n")
    assert client.transport.read_line(1.0) == b"z,Protocol error\r\n"


def test_pulled_cable_raises_link_error_and_the_port_comes_back(client, emulator):
    old = emulator.device
    emulator.disconnect()
    assert not os.path.lexists(emulator.link_path)
    with pytest.raises(LinkError):
        client.request("N")
    client.transport.close()
    with pytest.raises(LinkError, match="cannot open"):
        client.transport.open()
    emulator.connect()
    assert os.path.realpath(emulator.link_path) == emulator.device
    client.transport.open()
    assert client.request("B") == ("5.02", "5.01")
    assert old is not None


def test_transport_splits_a_babbling_line(client, emulator):
    # 300 bytes with no line end come back as one garbage line, not an endless buffer.
    os.write(emulator.port.master, b"x" * 300)
    line = client.transport.read_line(1.0)
    assert len(line) == 256
    # The 44 left over prefix the next reply: garbage, so the client resends.
    client.reply_timeout_s = 0.1
    assert client.request("H") == emulator.robot.encoders()
    assert client.stats.garbage == 1 and client.stats.retries == 1
