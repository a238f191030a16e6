"""The serial emulator: a pty, the protocol server, faults, pacing and the robot's clock.

    robot = EmulatedKhepera(Simulator(load_world("arena"), seed=0, speed_limit_units=127))
    emu = SerialEmulator(robot, "/tmp/khepera/ttyKH0", baud=9600)
    emu.start()          # the device link exists now; any serial program can open it
    ...
    emu.stop()

Two threads: one steps the simulated robot in real time, one control period at a time
(real_time=False: no stepping thread, the caller steps); the other serves the port:
reads command lines (ended by CR or LF), waits until their bytes would have arrived at
`baud`, answers from the robot, and hands each reply over when its bytes would have left.
Every exchange is reported to `on_exchange(dict)` and, if event_log is given, appended
to that file as one JSON line: {t, step, rx, tx, fault, ...}.

When the client's line settings (read back from the pty) differ from the robot's
(check_line_settings), the robot sees garbage, as on a real line: nothing is executed
and a line of random bytes is sent back.
"""

from __future__ import annotations

import json
import os
import select
import threading
import time

from .faults import FaultConfig, FaultInjector, garbage_bytes
from .pty_port import PtyPort
from .wire import WireClock, sleep_until

READ_SIZE = 4096
MAX_COMMAND_BYTES = 256


class SerialEmulator:
    def __init__(
        self,
        robot,
        link_path: str,
        baud: int = 9600,
        data_bits: int = 8,
        parity: str = "N",
        stop_bits: int = 2,
        pace: bool = True,
        check_line_settings: bool = True,
        faults: FaultConfig = FaultConfig(),
        fault_seed: int = 0,
        reply_latency_s: float = 0.0,
        real_time: bool = True,
        event_log: str | None = None,
        on_exchange=None,
        on_event=None,
        clock=time.monotonic,
    ):
        if reply_latency_s < 0:
            raise ValueError(f"reply_latency_s must be >= 0, got {reply_latency_s}")
        self.robot = robot
        self.port = PtyPort(link_path, baud, data_bits, parity, stop_bits)
        self.expected = (baud, data_bits, parity, stop_bits)
        bits = 1 + data_bits + (0 if parity == "N" else 1) + stop_bits
        self.wire = WireClock(baud if pace else 0, bits)
        self.check_line_settings = check_line_settings
        self.injector = FaultInjector(faults, fault_seed)
        self.reply_latency_s = reply_latency_s
        self.real_time = real_time
        self.clock = clock
        self.on_exchange, self.on_event = on_exchange, on_event
        self._log = open(event_log, "a", buffering=1, encoding="utf-8") if event_log else None
        self._log_lock = threading.Lock()
        self._running = threading.Event()
        self._connected = threading.Event()
        self._port_lock = threading.Lock()
        self._threads = []
        self._mismatch_reported = None
        self.counters = dict(commands=0, replies=0, faults=0, disconnects=0, mismatched=0)
        self.schedule = None  # (every_s, for_s): periodic cable pulls

    # --- life cycle ---------------------------------------------------------------
    @property
    def link_path(self) -> str:
        return self.port.link_path

    @property
    def device(self):
        return self.port.device

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    def start(self):
        self.connect()
        self._running.set()
        targets = [self._serve]
        if self.real_time:
            targets.append(self._run_clock)
        if self.schedule:
            targets.append(self._run_schedule)
        for target in targets:
            t = threading.Thread(target=target, name=f"emulator-{target.__name__}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def stop(self):
        self._running.clear()
        for t in self._threads:
            t.join(2.0)
        self._threads.clear()
        with self._port_lock:
            self.port.close()
            self._connected.clear()
        if self._log:
            with self._log_lock:
                self._log.close()
                self._log = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def connect(self):
        """Plug the cable in (a fresh pty under the same link)."""
        with self._port_lock:
            if self.port.is_open:
                return self.port.device
            device = self.port.open()
            self.wire.reset()
            self._connected.set()
        self._event("connected", device=device, link=self.link_path)
        return device

    def disconnect(self):
        """Pull the cable: the link disappears, clients get end of file. The robot keeps its last command."""
        with self._port_lock:
            if not self.port.is_open:
                return
            self._connected.clear()
            self.port.close()
            self.counters["disconnects"] += 1
        self._event("disconnected", link=self.link_path)

    def set_faults(self, faults: FaultConfig):
        self.injector.config = faults

    # --- records ------------------------------------------------------------------
    def _record(self, entry: dict):
        entry.setdefault("t", self.clock())
        if self._log:
            with self._log_lock:
                if self._log:
                    self._log.write(json.dumps(entry) + "\n")
        if self.on_exchange and "rx" in entry:
            self.on_exchange(entry)

    def _event(self, what: str, **info):
        entry = dict(event=what, **info)
        self._record(entry)
        if self.on_event:
            self.on_event(entry)

    # --- robot clock ----------------------------------------------------------------
    def _run_clock(self):
        period = self.robot.sim.control_period_s
        next_t = self.clock() + period
        while self._running.is_set():
            sleep_until_or_stop(next_t, self._running, self.clock)
            if not self._running.is_set():
                return
            self.robot.step()
            next_t += period
            now = self.clock()
            if next_t < now - period:  # fell behind (machine busy): don't catch up in a burst
                next_t = now + period

    def _run_schedule(self):
        every, down = self.schedule
        t = self.clock() + every
        while self._running.is_set():
            sleep_until_or_stop(t, self._running, self.clock)
            if not self._running.is_set():
                return
            self.disconnect()
            sleep_until_or_stop(self.clock() + down, self._running, self.clock)
            if self._running.is_set():
                self.connect()
            t = self.clock() + every

    # --- serial service --------------------------------------------------------------
    def _serve(self):
        buf = bytearray()
        fd = None
        while self._running.is_set():
            if not self._connected.wait(0.05):
                buf.clear()
                fd = None
                continue
            master = self.port.master
            if master is None:
                continue
            if master != fd:
                fd, buf = master, bytearray()
            try:
                ready, _, _ = select.select([fd], [], [], 0.05)
                if not ready:
                    continue
                data = os.read(fd, READ_SIZE)
            except (OSError, ValueError):
                continue  # closed under us by disconnect()
            seen_at = self.clock()
            buf += data
            while True:
                cut = min((i for i in (buf.find(b"\n"), buf.find(b"\r")) if i >= 0), default=-1)
                if cut < 0:
                    if len(buf) > MAX_COMMAND_BYTES:  # babble without a line end: drop it
                        self.wire.received(len(buf), seen_at)
                        self._record(dict(rx=buf[:64].decode("latin-1"), tx=None, fault="", note="overlong"))
                        buf.clear()
                    break
                line = bytes(buf[:cut])
                del buf[: cut + 1]
                self._exchange(fd, line, self.wire.received(len(line) + 1, seen_at))

    def _settings_match(self) -> bool:
        if not self.check_line_settings:
            return True
        try:
            actual = self.port.line_settings()
        except (OSError, TypeError):
            return True
        if actual == self.expected:
            self._mismatch_reported = None
            return True
        if self._mismatch_reported != actual:
            self._mismatch_reported = actual
            self._event("line settings mismatch", client="%s %d%s%d" % actual, robot="%s %d%s%d" % self.expected)
        return False

    def _exchange(self, fd, line: bytes, arrived_at: float):
        if not line.strip(b" "):
            return
        sleep_until(arrived_at, self.clock)
        entry = dict(rx=line.decode("latin-1"))
        self.counters["commands"] += 1
        if not self._settings_match():
            self.counters["mismatched"] += 1
            entry["step"] = self.robot.sim.step_count
            pieces, delay, fault = [garbage_bytes(self.injector.rng, max(2, len(line) // 2))], 0.0, "line settings"
        else:
            with self.robot.lock:  # the step the reply was computed at
                entry["step"] = self.robot.sim.step_count
                reply = self.robot.handle(line)
            if reply is None:
                return
            delay, pieces, fault = self.injector.plan(reply)
            entry["reply"] = reply.decode("ascii").rstrip("\r\n")
        if fault:
            self.counters["faults"] += 1
        ready = arrived_at + self.reply_latency_s + delay
        # Logged before the first byte goes out: whoever reads the reply finds it logged.
        self.counters["replies"] += bool(pieces)
        entry.update(tx="".join(p.decode("latin-1") for p in pieces).rstrip("\r\n") if pieces else None, fault=fault)
        self._record(entry)
        for piece in pieces:
            done = self.wire.sent(len(piece), ready)
            sleep_until(done, self.clock)
            try:
                os.write(fd, piece)
            except OSError as e:
                self._event("write failed", rx=entry["rx"], error=str(e))
                break
            ready = done


def sleep_until_or_stop(t: float, running: threading.Event, clock=time.monotonic):
    """Sleep until t, waking early when `running` is cleared."""
    while running.is_set():
        remaining = t - clock()
        if remaining <= 0:
            return
        if remaining > 0.05:
            time.sleep(0.05)
        else:
            sleep_until(t, clock)
            return
