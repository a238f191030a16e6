"""The Khepera II serial protocol (K-Team manual v1.1 section 6.2), pure: no serial, no ROS.

A command is one ASCII line, an upper-case letter and comma-separated integer arguments,
ended by LF: ``D,5,-5\\n``. The robot answers one line ended by CR LF whose first character
is the command letter in lower case, then the reply fields: ``d\\r\\n``, ``n,100,...\\r\\n``.

This module is the one definition of the protocol in the stack: the driver encodes
commands and parses replies with it, the serial emulator (khepera_sim.emulator) parses
commands and encodes replies with it.

    encode_command("D", 5, -5)                  -> b"D,5,-5\\n"
    parse_reply(b"n,1,2,3,4,5,6,7,8\\r\\n", "N") -> (1, 2, 3, 4, 5, 6, 7, 8)
    Client(transport).request("N")              -> the same, with retries (see Client)

Error lines: a reply whose first field is not the expected echo letter and that reads as
an error message (``z,...`` or containing "error"/"not found"/"unknown") raises
ErrorReply; the client resends the command like for any other bad reply (a corrupted
command is the usual cause) and reports the text when the retries are spent.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

LINE_END_COMMAND = b"\n"
LINE_END_REPLY = b"\r\n"
MAX_LINE_BYTES = 256  # longer than any reply: a line this long without LF is garbage
ERROR_LETTER = "z"  # the emulator's error line: "z,Command not found"
ERROR_WORDS = ("error", "not found", "unknown", "invalid")

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
PROXIMITY_MAX = 1023  # 10-bit readings
SPEED_MAX = 127  # D,l,r accepts -127..127 pulses per 10 ms
PWM_MAX = 255
KHEPERA_BAUDS = (9600, 19200, 38400, 57600, 115200)  # the robot's start modes (doc/khepera_ii.md)
# What a serial line may be set to (slower and faster rates for adapters and tests).
BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400)


@dataclass(frozen=True)
class CommandSpec:
    """One command: argument ranges (inclusive) and the reply's field kinds.

    reply: a tuple of field kinds, 'i' integer, 's' text (versions), '*' the rest of
    the line verbatim (turret replies); () for a bare acknowledgement.
    """

    letter: str
    meaning: str
    args: tuple = ()  # ((name, lo, hi), ...)
    reply: tuple = ()
    reply_ranges: tuple = ()  # (lo, hi) per integer reply field, () = int32


def _int32(name):
    return (name, INT32_MIN, INT32_MAX)


_U16 = (0, 65535)
_PROX = tuple((0, PROXIMITY_MAX) for _ in range(8))

COMMANDS = {
    c.letter: c
    for c in (
        CommandSpec("A", "set speed PID", (("Kp", 0, 65535), ("Ki", 0, 65535), ("Kd", 0, 65535))),
        CommandSpec("B", "read BIOS and protocol versions", (), ("s", "s")),
        CommandSpec("C", "position target, pulses", (_int32("left"), _int32("right"))),
        CommandSpec(
            "D", "wheel speeds, pulses per 10 ms", (("left", -SPEED_MAX, SPEED_MAX), ("right", -SPEED_MAX, SPEED_MAX))
        ),
        CommandSpec("E", "read instantaneous speeds", (), ("i", "i"), ((-SPEED_MAX, SPEED_MAX),) * 2),
        CommandSpec("F", "set position PID", (("Kp", 0, 65535), ("Ki", 0, 65535), ("Kd", 0, 65535))),
        CommandSpec("G", "set position counters", (_int32("left"), _int32("right"))),
        CommandSpec("H", "read position counters, pulses", (), ("i", "i")),
        CommandSpec("I", "read ADC channel (10 bit)", (("channel", 0, 5),), ("i",), ((0, 1023),)),
        CommandSpec(
            "J",
            "set speed profile",
            (("max_left", 0, SPEED_MAX), ("acc_left", 0, 255), ("max_right", 0, SPEED_MAX), ("acc_right", 0, 255)),
        ),
        CommandSpec("K", "read motion controller status", (), ("i",) * 6, ((0, 65535),) * 6),
        CommandSpec("L", "LED n: 0 off, 1 on, 2 toggle", (("led", 0, 1), ("action", 0, 2))),
        CommandSpec("N", "read proximity sensors", (), ("i",) * 8, _PROX),
        CommandSpec("O", "read ambient light sensors", (), ("i",) * 8, _PROX),
        CommandSpec("P", "direct PWM", (("left", -PWM_MAX, PWM_MAX), ("right", -PWM_MAX, PWM_MAX))),
        CommandSpec("R", "read extension-bus byte", (("address", 0, 255),), ("i",), ((0, 255),)),
        CommandSpec("T", "turret command", (("turret_id", 0, 31),), ("i", "*")),
        CommandSpec("W", "write extension-bus byte", (("data", 0, 255), ("address", 0, 255))),
    )
}


# --- errors -------------------------------------------------------------------
class ProtocolError(Exception):
    """A line that is not a valid reply (base class)."""


class GarbageReply(ProtocolError):
    """Bytes that are no reply at all: non-ASCII, unparsable numbers, wrong field count."""


class EchoMismatch(ProtocolError):
    """A well-formed reply to another command (a late reply, or a confused robot)."""

    def __init__(self, expected: str, got: str, line: bytes):
        super().__init__(f"expected a reply starting with '{expected}', got '{got}': {line!r}")
        self.expected, self.got, self.line = expected, got, line


class ErrorReply(ProtocolError):
    """The robot answered an error line (e.g. 'z,Command not found')."""


class LinkError(Exception):
    """The link itself failed: port missing, closed, I/O error. Raised by transports."""


class RequestFailed(Exception):
    """No valid reply after every retry; `last` is the last ProtocolError or 'no reply'."""

    def __init__(self, letter: str, attempts: int, last: str):
        super().__init__(f"command {letter}: no valid reply after {attempts} attempt(s); last: {last}")
        self.letter, self.attempts, self.last = letter, attempts, last


# --- commands -----------------------------------------------------------------
def encode_command(letter: str, *args, terminator: bytes = LINE_END_COMMAND) -> bytes:
    """The command line for `letter` with integer arguments, checked against its spec.

    Raises ValueError naming the argument for a wrong count, a non-integer (NaN, inf,
    2.5) or a value out of the robot's range. T (turret) takes the turret id and then one
    text argument, the turret's own command.
    """
    spec = COMMANDS.get(letter)
    if spec is None:
        raise ValueError(f"unknown Khepera II command {letter!r}; known: {''.join(sorted(COMMANDS))}")
    if letter == "T":
        if len(args) != 2 or not isinstance(args[1], str):
            raise ValueError("T takes the turret id and the turret command text, e.g. ('T', 1, 'B')")
        tid = _check_int("T", "turret_id", args[0], 0, 31)
        text = args[1]
        if not text.isascii() or any(c in text for c in "\r\n"):
            raise ValueError(f"turret command must be one line of ASCII, got {text!r}")
        return f"T,{tid},{text}".encode("ascii") + terminator
    if len(args) != len(spec.args):
        raise ValueError(f"{letter} ({spec.meaning}) takes {len(spec.args)} argument(s), got {len(args)}")
    values = [_check_int(letter, name, v, lo, hi) for v, (name, lo, hi) in zip(args, spec.args)]
    return ",".join([letter] + [str(v) for v in values]).encode("ascii") + terminator


def _check_int(letter, name, value, lo, hi) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{letter} {name} must be an integer, got {value!r}")
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{letter} {name} must be an integer, got {value!r}") from None
    if not math.isfinite(f) or f != int(f):
        raise ValueError(f"{letter} {name} must be a finite integer, got {value!r}")
    v = int(f)
    if not lo <= v <= hi:
        raise ValueError(f"{letter} {name} must be in [{lo}, {hi}], got {v}")
    return v


def set_speed(left: int, right: int) -> bytes:
    return encode_command("D", left, right)


def stop() -> bytes:
    return encode_command("D", 0, 0)


def parse_command(line: bytes) -> tuple[str, tuple]:
    """Robot side: a command line -> (letter, integer args) (T: (id, text)).

    Raises GarbageReply for bytes that are not a command (the emulator answers them with
    nothing, as the robot would), ValueError for a known letter with bad arguments, and
    KeyError for an unknown letter (the emulator answers an error line).
    """
    text = _ascii_line(line, strip=b"\r\n ")
    if not text:
        raise GarbageReply("empty line")
    letter = text[0].upper()
    if not letter.isalpha():
        raise GarbageReply(f"not a command: {line!r}")
    if letter not in COMMANDS:
        raise KeyError(letter)
    parts = text.split(",")
    if letter == "T":
        if len(parts) < 3:
            raise ValueError("T needs a turret id and a command")
        return "T", (_parse_int(parts[1], ValueError), ",".join(parts[2:]))
    args = tuple(_parse_int(p, ValueError) for p in parts[1:])
    spec = COMMANDS[letter]
    if len(args) != len(spec.args):
        raise ValueError(f"{letter} takes {len(spec.args)} argument(s), got {len(args)}")
    for v, (name, lo, hi) in zip(args, spec.args):
        if not lo <= v <= hi:
            raise ValueError(f"{letter} {name} must be in [{lo}, {hi}], got {v}")
    return letter, args


# --- replies ------------------------------------------------------------------
def encode_reply(letter: str, *fields) -> bytes:
    """Robot side: the reply line to command `letter` (fields are ints or text)."""
    return ",".join([letter.lower()] + [str(f) for f in fields]).encode("ascii") + LINE_END_REPLY


def encode_error(text: str = "Command not found") -> bytes:
    return f"{ERROR_LETTER},{text}".encode("ascii") + LINE_END_REPLY


def _ascii_line(line: bytes, strip=b"\r\n") -> str:
    if not isinstance(line, (bytes, bytearray)):
        raise GarbageReply(f"a reply must be bytes, got {type(line).__name__}")
    body = bytes(line).strip(strip)
    if any(b < 0x20 or b > 0x7E for b in body):
        raise GarbageReply(f"non-printable bytes in line {bytes(line)!r}")
    return body.decode("ascii")


def _parse_int(text: str, exc=GarbageReply) -> int:
    t = text.strip()
    if not t or not (t.lstrip("+-").isdigit()):
        raise exc(f"not an integer: {text!r}")
    return int(t)


def parse_reply(line: bytes, letter: str) -> tuple:
    """Values of the robot's reply `line` to command `letter` (upper case).

    Raises GarbageReply (not a reply, wrong field count, numbers out of range),
    EchoMismatch (a valid-looking reply to another command) or ErrorReply.
    """
    spec = COMMANDS[letter]
    text = _ascii_line(line)
    if not text:
        raise GarbageReply("empty line")
    parts = text.split(",")
    head = parts[0]
    if head != letter.lower():
        lowered = text.lower()
        if head == ERROR_LETTER or any(w in lowered for w in ERROR_WORDS):
            raise ErrorReply(f"robot answered an error line to {letter}: {text!r}")
        if len(head) == 1 and head.islower():
            raise EchoMismatch(letter.lower(), head, bytes(line))
        raise GarbageReply(f"reply to {letter} does not start with '{letter.lower()}': {bytes(line)!r}")
    fields = parts[1:]
    if spec.reply and spec.reply[-1] == "*":
        if len(fields) < len(spec.reply) - 1:
            raise GarbageReply(
                f"reply to {letter} has {len(fields)} field(s), expected at least {len(spec.reply) - 1}: {text!r}"
            )
        head_fields = fields[: len(spec.reply) - 1]
        rest = ",".join(fields[len(spec.reply) - 1 :])
        return tuple(_parse_int(f) for f in head_fields) + (rest,)
    if len(fields) != len(spec.reply):
        raise GarbageReply(f"reply to {letter} has {len(fields)} field(s), expected {len(spec.reply)}: {text!r}")
    values: list[int | str] = []
    for i, (kind, f) in enumerate(zip(spec.reply, fields)):
        if kind == "s":
            if not f.strip():
                raise GarbageReply(f"empty text field {i} in reply to {letter}: {text!r}")
            values.append(f.strip())
            continue
        v = _parse_int(f)
        lo, hi = spec.reply_ranges[i] if spec.reply_ranges else (INT32_MIN, INT32_MAX)
        if not lo <= v <= hi:
            raise GarbageReply(f"field {i} of reply to {letter} out of range [{lo}, {hi}]: {v}")
        values.append(v)
    return tuple(values)


# --- request / reply with retries --------------------------------------------
@dataclass
class LinkStats:
    """Counters of one link (reported on /diagnostics)."""

    requests: int = 0
    replies: int = 0
    retries: int = 0
    timeouts: int = 0
    garbage: int = 0
    echo_mismatches: int = 0
    error_lines: int = 0
    failed_requests: int = 0
    bytes_out: int = 0
    bytes_in: int = 0
    last_error: str = ""

    def note(self, text: str):
        self.last_error = text


class Client:
    """Request/reply over a line transport, with the echo-letter check and retries.

    transport: an object with write(bytes), read_line(timeout_s) -> bytes | None (None
    on timeout; LinkError when the link is gone) and reset_input().

    One request: send the command; read up to `reads_per_attempt` lines within
    `reply_timeout_s`, skipping lines that are garbage or echo another letter (a late
    reply to an earlier command); if none fits, drop what is buffered and resend, up to
    `retries` times. Raises RequestFailed when every attempt failed, LinkError when the
    transport failed (never retried here: the caller reconnects).
    """

    def __init__(
        self,
        transport,
        retries: int = 3,
        reply_timeout_s: float = 0.2,
        reads_per_attempt: int = 3,
        stats: LinkStats | None = None,
        clock=time.monotonic,
    ):
        if retries < 0 or reads_per_attempt < 1 or not reply_timeout_s > 0:
            raise ValueError(
                f"need retries >= 0, reads_per_attempt >= 1, reply_timeout_s > 0; got "
                f"{retries}, {reads_per_attempt}, {reply_timeout_s}"
            )
        self.transport = transport
        self.retries, self.reply_timeout_s, self.reads_per_attempt = retries, reply_timeout_s, reads_per_attempt
        self.stats = stats or LinkStats()
        self.clock = clock

    def request(self, letter: str, *args, retries: int | None = None) -> tuple:
        line = encode_command(letter, *args)
        retries = self.retries if retries is None else retries
        st = self.stats
        st.requests += 1
        last = "no reply"
        for attempt in range(retries + 1):
            if attempt:
                st.retries += 1
                self.transport.reset_input()
            self.transport.write(line)
            st.bytes_out += len(line)
            deadline = self.clock() + self.reply_timeout_s
            for _ in range(self.reads_per_attempt):
                remaining = deadline - self.clock()
                reply = self.transport.read_line(max(remaining, 0.0)) if remaining > 0 else None
                if reply is None:
                    st.timeouts += 1
                    last = f"no reply within {self.reply_timeout_s:g} s"
                    break
                st.bytes_in += len(reply)
                try:
                    values = parse_reply(reply, letter)
                except EchoMismatch as e:
                    st.echo_mismatches += 1
                    last = str(e)
                    continue
                except ErrorReply as e:
                    st.error_lines += 1
                    last = str(e)
                    break
                except GarbageReply as e:
                    st.garbage += 1
                    last = str(e)
                    continue
                st.replies += 1
                return values
        st.failed_requests += 1
        st.note(f"{letter}: {last}")
        raise RequestFailed(letter, retries + 1, last)
