"""The driver's state machine, pure (no ROS): poll cycle, watchdog, faults, reconnection.

One `cycle()` per control period, called by one thread (the node's poll thread):

    DISCONNECTED --open + handshake (B, D,0,0, H) ok--> OK
    OK --a request fails after its retries--> DEGRADED (robot told D,0,0 at once)
    DEGRADED --a whole cycle ok--> OK (the commanded speeds are sent again)
    DEGRADED --`link_lost_after` failed cycles in a row--> DISCONNECTED
    any --transport error (port gone, EOF, I/O error)--> DISCONNECTED
    DISCONNECTED --retry after backoff (doubling from backoff_min_s to backoff_max_s)--> ...

A cycle in OK/DEGRADED sends D when the target differs from what the robot last
acknowledged, then reads N, H (if poll_encoders) and O (if poll_ambient). The target is
the last command, clamped to speed_limit and rounded (the robot runs integers), or
(0, 0) while DEGRADED or when no command came for command_timeout_s (the watchdog;
0 disables it). Before the first command the robot is kept stopped.

set_command() may be called from any thread. shutdown() sends D,0,0 and closes the port.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from dataclasses import dataclass, field
from enum import Enum

from khepera_common.model import DEFAULT_MODEL
from khepera_common.odometry import OdometryState, counter_delta, odometry_step

from khepera_protocol.protocol import SPEED_MAX, Client, LinkError, LinkStats, RequestFailed

# 127 units = 127 pulses / 10 ms = 12 700 pulses/s is the robot's top speed: counts that
# moved more than twice that (plus a margin) since the last reading are a reset, not motion.
MAX_PULSES_PER_S = 2.0 * DEFAULT_MODEL.protocol_speed_limit / DEFAULT_MODEL.pulse_period_s
JUMP_MARGIN_PULSES = 200


class LinkState(str, Enum):
    DISCONNECTED = "disconnected"
    OK = "ok"
    DEGRADED = "degraded"


# diagnostic_msgs/DiagnosticStatus levels
OK_LEVEL, WARN_LEVEL, ERROR_LEVEL = 0, 1, 2


@dataclass(frozen=True)
class DriverConfig:
    """Settings of the driver core; each is a node parameter of the same name."""

    control_period_s: float = 0.1
    speed_limit: float = 20.0  # speed units; the thesis uses +-20, the robot +-127
    command_timeout_s: float = 1.0  # watchdog; 0 disables
    retries: int = 3  # resends after the first attempt
    reply_timeout_s: float = 0.2  # per attempt
    reads_per_attempt: int = 3  # lines read per attempt before resending
    poll_encoders: bool = True
    poll_ambient: bool = False
    link_lost_after: int = 3  # failed cycles in a row before the port is reopened
    command_refresh_s: float = 1.0  # resend an unchanged D this often (a robot that reset
    # itself forgets its speeds); 0 = only on change
    backoff_min_s: float = 0.2
    backoff_max_s: float = 5.0
    pulse_m: float = DEFAULT_MODEL.pulse_m
    wheel_base_m: float = DEFAULT_MODEL.wheel_base_m

    def __post_init__(self):
        def positive(name, hi=math.inf):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= hi):
                raise ValueError(f"{name} must be a number in (0, {hi:g}], got {v!r}")

        positive("control_period_s", 10.0)
        positive("speed_limit", SPEED_MAX)
        positive("reply_timeout_s", 10.0)
        positive("backoff_min_s", 60.0)
        positive("backoff_max_s", 600.0)
        positive("pulse_m", 0.01)
        positive("wheel_base_m", 1.0)
        if not (
            isinstance(self.command_refresh_s, (int, float))
            and math.isfinite(self.command_refresh_s)
            and self.command_refresh_s >= 0
        ):
            raise ValueError(
                f"command_refresh_s must be >= 0 s (0: send D only on change), got {self.command_refresh_s!r}"
            )
        if not (
            isinstance(self.command_timeout_s, (int, float))
            and math.isfinite(self.command_timeout_s)
            and self.command_timeout_s >= 0
        ):
            raise ValueError(
                f"command_timeout_s must be >= 0 s (0 disables the watchdog), got {self.command_timeout_s!r}"
            )
        for name, lo, hi in (("retries", 0, 20), ("reads_per_attempt", 1, 20), ("link_lost_after", 1, 1000)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {v!r}")
        if self.backoff_max_s < self.backoff_min_s:
            raise ValueError(f"backoff_max_s ({self.backoff_max_s}) must be >= backoff_min_s ({self.backoff_min_s})")


def clamp_command(left, right, limit: float) -> tuple[float, float]:
    """Finite wheel command clamped to +-limit; ValueError for NaN, inf or non-numbers."""
    for name, v in (("left", left), ("right", right)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"wheel command {name} must be a finite number, got {v!r}")
    return (min(max(float(left), -limit), limit), min(max(float(right), -limit), limit))


def executed_units(command, limit: float) -> tuple[int, int]:
    """What the robot runs: the clamped command rounded to integers (and within +-limit)."""
    lim = int(math.floor(limit))
    return tuple(max(-lim, min(lim, int(round(c)))) for c in command)


@dataclass
class CycleResult:
    state: LinkState
    ok: bool = False  # every request of this cycle was answered
    proximity: tuple | None = None  # 8 raw values
    ambient: tuple | None = None
    encoders: tuple | None = None  # pulses
    odometry: OdometryState | None = None  # khepera_common.odometry state after this cycle's H
    odometry_time_s: float | None = None  # clock time of that H reading
    executed: tuple | None = None  # speeds the robot acknowledged (None: unknown)
    events: list = field(default_factory=list)  # (level, text): level debug/info/warn/error


class DriverCore:
    """Owns the transport (reopened on reconnect) and the protocol client."""

    def __init__(self, config: DriverConfig, transport, clock=time.monotonic):
        self.config = config
        self.transport = transport
        self.clock = clock
        self.stats = LinkStats()
        self.client = Client(
            transport, config.retries, config.reply_timeout_s, config.reads_per_attempt, stats=self.stats
        )
        self.state = LinkState.DISCONNECTED
        self._lock = threading.Lock()
        self._command = (0.0, 0.0)
        self._command_time = None
        self.sent = None  # speeds the robot last acknowledged; None = unknown
        self.sent_time = -math.inf
        self.watchdog_stopped = False
        self.model = dataclasses.replace(DEFAULT_MODEL, pulse_m=config.pulse_m, wheel_base_m=config.wheel_base_m)
        self.odom = OdometryState()
        self.odom_time = None
        self.versions = None
        self.consecutive_failures = 0
        self.connect_failures = 0
        self.next_attempt = 0.0
        self.counters = dict(
            cycles=0, ok_cycles=0, failed_cycles=0, connects=0, link_losses=0, encoder_jumps=0, rejected_commands=0
        )
        self.last_event = ""

    # --- commands (any thread) -----------------------------------------------------
    def set_command(self, left, right, now: float | None = None) -> tuple[float, float]:
        try:
            kept = clamp_command(left, right, self.config.speed_limit)
        except ValueError:
            self.counters["rejected_commands"] += 1
            raise
        with self._lock:
            self._command = kept
            self._command_time = self.clock() if now is None else now
        return kept

    def set_config(self, config: DriverConfig):
        """Apply changed settings (validated by DriverConfig) from the next cycle on."""
        self.config = config
        self.model = dataclasses.replace(DEFAULT_MODEL, pulse_m=config.pulse_m, wheel_base_m=config.wheel_base_m)
        self.client.retries, self.client.reply_timeout_s = config.retries, config.reply_timeout_s
        self.client.reads_per_attempt = config.reads_per_attempt

    def target(self, now: float, events=None) -> tuple[int, int]:
        with self._lock:
            command, t = self._command, self._command_time
        timeout = self.config.command_timeout_s
        if t is None:
            return (0, 0)
        if timeout > 0 and now - t > timeout:
            if not self.watchdog_stopped and events is not None:
                events.append(("warn", f"watchdog: no command for {timeout:g} s, stopping the motors"))
            self.watchdog_stopped = True
            return (0, 0)
        if self.watchdog_stopped and events is not None:
            events.append(("info", "commands are coming again, watchdog released"))
        self.watchdog_stopped = False
        if self.state is LinkState.DEGRADED:
            return (0, 0)
        return executed_units(command, self.config.speed_limit)

    # --- the cycle (poll thread) ------------------------------------------------------
    def cycle(self, now: float | None = None) -> CycleResult:
        now = self.clock() if now is None else now
        self.counters["cycles"] += 1
        result = CycleResult(self.state)
        if self.state is LinkState.DISCONNECTED:
            if now >= self.next_attempt:
                self._connect(now, result)
            result.state = self.state
            result.executed = self.sent
            return result
        target = self.target(now, result.events)
        c = self.client
        try:
            refresh = self.config.command_refresh_s
            if target != self.sent or (refresh > 0 and now - self.sent_time >= refresh):
                c.request("D", *target)
                self.sent, self.sent_time = target, now
            result.proximity = c.request("N")
            if self.config.poll_encoders:
                result.encoders = c.request("H")
                self._integrate(result.encoders, now, result)
            if self.config.poll_ambient:
                result.ambient = c.request("O")
        except RequestFailed as e:
            self._fault(e, now, result)
        except LinkError as e:
            self._lose_link(str(e), now, result)
        else:
            result.ok = True
            self.counters["ok_cycles"] += 1
            self.consecutive_failures = 0
            if self.state is LinkState.DEGRADED:
                self.state = LinkState.OK
                self._event(result, "info", "link recovered: the robot answers again")
        result.state = self.state
        result.executed = self.sent
        return result

    def _integrate(self, counts, t, result):
        """Odometry from a new H reading at clock time t (khepera_common.odometry, the sim's own)."""
        st = self.odom
        if st.encoders is None:
            self.odom = odometry_step(st, counts, 1.0, self.model)  # baseline only
        else:
            dt = t - self.odom_time
            dl, dr = counter_delta(counts[0], st.encoders[0]), counter_delta(counts[1], st.encoders[1])
            limit = MAX_PULSES_PER_S * max(dt, 0.0) + JUMP_MARGIN_PULSES
            if abs(dl) > limit or abs(dr) > limit:
                self.counters["encoder_jumps"] += 1
                self._event(
                    result,
                    "warn",
                    f"encoder counts jumped by ({dl}, {dr}) pulses in {dt:.2f} s "
                    f"(robot reset?); odometry re-baselined, pose kept",
                )
                self.odom = OdometryState(st.pose, (int(counts[0]), int(counts[1])), (0.0, 0.0))
                self.sent = None  # a reset robot forgot its speeds: send them again
            elif dt > 0:
                self.odom = odometry_step(st, counts, dt, self.model)
        self.odom_time = t
        result.odometry, result.odometry_time_s = self.odom, t

    def _event(self, result, level, text):
        result.events.append((level, text))
        self.last_event = text

    def _connect(self, now, result):
        c = self.client
        try:
            self.transport.open()
            self.versions = c.request("B")
            c.request("D", 0, 0)
            self.sent, self.sent_time = (0, 0), now
            self.odom = OdometryState(self.odom.pose, None, (0.0, 0.0))  # counts may have restarted
            if self.config.poll_encoders:
                self._integrate(c.request("H"), now, result)
        except (LinkError, RequestFailed) as e:
            self.transport.close()
            self.sent = None
            self.connect_failures += 1
            delay = min(self.config.backoff_max_s, self.config.backoff_min_s * 2 ** min(self.connect_failures - 1, 30))
            self.next_attempt = now + delay
            hint = (
                ""
                if isinstance(e, LinkError)
                else " (the port opened but no valid reply came: robot off, or baud/stop bits differ?)"
            )
            self.stats.note(str(e))
            level = "error" if self.connect_failures in (1, 2, 4, 8, 16) or self.connect_failures % 32 == 0 else "debug"
            self._event(
                result,
                level,
                f"connect attempt {self.connect_failures} failed: {e}{hint}; next try in {delay:.1f} s",
            )
            return
        self.state = LinkState.OK
        self.connect_failures = 0
        self.consecutive_failures = 0
        self.counters["connects"] += 1
        self._event(
            result,
            "info",
            f"connected to {self._describe()}: BIOS {self.versions[0]}, protocol "
            f"{self.versions[1]}; motors stopped until the first command",
        )

    def _describe(self):
        d = getattr(self.transport, "describe", None)
        return d() if d else "robot"

    def _fault(self, error: RequestFailed, now, result):
        self.counters["failed_cycles"] += 1
        self.consecutive_failures += 1
        first = self.state is LinkState.OK
        self.state = LinkState.DEGRADED
        self.sent = None
        self.stats.note(str(error))
        try:
            self.client.request("D", 0, 0, retries=1)
            self.sent = (0, 0)
            stopped = "robot told to stop"
        except RequestFailed:
            stopped = "stop command not acknowledged either (will keep sending it)"
        except LinkError as e:
            self._lose_link(str(e), now, result)
            return
        if first or self.consecutive_failures == self.config.link_lost_after:
            self._event(result, "warn", f"fault: {error}; {stopped}")
        if self.consecutive_failures >= self.config.link_lost_after:
            self._lose_link(f"{self.consecutive_failures} failed cycles in a row (last: {error.last})", now, result)

    def _lose_link(self, why: str, now, result):
        if self.transport.is_open:
            try:  # best effort: the port may still carry it
                self.client.request("D", 0, 0, retries=0)
            except (RequestFailed, LinkError):
                pass
        self.transport.close()
        self.state = LinkState.DISCONNECTED
        self.sent = None
        self.counters["link_losses"] += 1
        self.consecutive_failures = 0
        self.connect_failures = 0
        self.next_attempt = now + self.config.backoff_min_s
        self.stats.note(why)
        self._event(result, "error", f"link lost: {why}; reconnecting (robot will be told D,0,0 first)")

    def emergency_stop(self):
        """Best-effort D,0,0 after an unexpected error; never raises."""
        try:
            if self.transport.is_open:
                self.client.request("D", 0, 0, retries=1)
                self.sent = (0, 0)
        except Exception:  # noqa: BLE001  last resort, the caller already reports the error
            self.sent = None

    # --- shutdown -------------------------------------------------------------------
    def shutdown(self) -> bool:
        """Send D,0,0 (with retries) and close the port. True if the robot acknowledged."""
        acknowledged = False
        if self.transport.is_open:
            try:
                self.client.request("D", 0, 0)
                acknowledged = True
                self.sent = (0, 0)
            except (RequestFailed, LinkError) as e:
                self.stats.note(f"stop on shutdown: {e}")
        self.transport.close()
        self.state = LinkState.DISCONNECTED
        return acknowledged

    # --- report -----------------------------------------------------------------------
    def diagnostics(self, now: float | None = None) -> tuple[int, str, dict]:
        """(level, message, key values) for diagnostic_msgs/DiagnosticStatus."""
        s = self.stats
        if self.state is LinkState.DISCONNECTED:
            level, message = ERROR_LEVEL, f"disconnected: {s.last_error or 'not connected yet'}"
        elif self.state is LinkState.DEGRADED:
            level, message = WARN_LEVEL, f"degraded, robot stopped: {s.last_error}"
        elif self.watchdog_stopped:
            level, message = OK_LEVEL, "connected; motors stopped by the command watchdog"
        else:
            level, message = OK_LEVEL, "connected"
        values = dict(
            state=self.state.value,
            port=self._describe(),
            bios_version=self.versions[0] if self.versions else "",
            protocol_version=self.versions[1] if self.versions else "",
            executed=str(self.sent),
            watchdog_stopped=self.watchdog_stopped,
            consecutive_failures=self.consecutive_failures,
            connect_failures=self.connect_failures,
            requests=s.requests,
            replies=s.replies,
            retries=s.retries,
            timeouts=s.timeouts,
            garbage_lines=s.garbage,
            echo_mismatches=s.echo_mismatches,
            error_lines=s.error_lines,
            failed_requests=s.failed_requests,
            bytes_out=s.bytes_out,
            bytes_in=s.bytes_in,
            last_error=s.last_error,
            last_event=self.last_event,
            **self.counters,
        )
        return level, message, values
