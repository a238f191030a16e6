"""Which desired command, observed heading change and prediction belong to one control step
(the correction node's input side). Pure: times are passed in, nothing is read from a clock.

Mode "stamp" (simulation; any source that stamps a step's messages with the step's time,
as the sim node does): the three inputs of a step carry the same stamp (the predictor
stamps each prediction with the step it predicts, predictor.prediction_stamp). A step is
ready when all three are in; it is released incomplete (the missing ones None: alpha is
left as it is that step) when a desired command of a later step arrives, or when the
caller's timeout for it has passed (`due`), so a lost message never stalls the robot.
Stamps match within `tolerance_ns` (stamps are floats turned into nanoseconds upstream).

Mode "latest" (the real robot, whose camera tracker stamps frames on its own clock): each
desired command is a step at once, with the newest observation and the newest prediction
received since the previous step (each used at most once).
"""

from __future__ import annotations

from dataclasses import dataclass

SYNC_MODES = ("stamp", "latest")


@dataclass(frozen=True)
class Step:
    stamp_ns: int
    desired: tuple  # (left, right), speed units
    observed: float | None  # rad per step, CCW
    predicted: float | None

    @property
    def complete(self) -> bool:
        return self.observed is not None and self.predicted is not None


class StepJoiner:
    def __init__(self, mode: str = "stamp", tolerance_ns: int = 1_000_000, max_pending: int = 64):
        if mode not in SYNC_MODES:
            raise ValueError(f"sync mode must be one of {SYNC_MODES}, got {mode!r}")
        self.mode, self.tolerance_ns, self.max_pending = mode, int(tolerance_ns), int(max_pending)
        self._pending: dict[int, dict] = {}  # stamp -> {"desired", "observed", "predicted", "since"}
        self._last_ns: int | None = None  # stamp of the last released step
        self._latest = {"observed": None, "predicted": None}
        self.dropped = 0  # inputs for steps already released

    def _slot(self, stamp_ns: int) -> dict | None:
        for key in self._pending:
            if abs(key - stamp_ns) <= self.tolerance_ns:
                return self._pending[key]
        if self._last_ns is not None and stamp_ns <= self._last_ns + self.tolerance_ns:
            self.dropped += 1
            return None
        slot = self._pending[stamp_ns] = {"desired": None, "observed": None, "predicted": None, "since": None}
        if len(self._pending) > self.max_pending:  # inputs that never got a command
            del self._pending[min(self._pending)]
        return slot

    def add(self, kind: str, stamp_ns: int, value, now_s: float = 0.0) -> list[Step]:
        """Add one input (kind 'desired' (left, right), 'observed' or 'predicted' rad) of
        the step stamped stamp_ns; returns the steps this makes ready, oldest first."""
        if kind not in ("desired", "observed", "predicted"):
            raise ValueError(f"unknown input kind {kind!r}")
        if self.mode == "latest":
            if kind != "desired":
                self._latest[kind] = value
                return []
            step = Step(int(stamp_ns), tuple(value), self._latest["observed"], self._latest["predicted"])
            self._latest = {"observed": None, "predicted": None}
            self._last_ns = int(stamp_ns)
            return [step]
        slot = self._slot(int(stamp_ns))
        if slot is None:
            return []
        slot[kind] = value
        if kind == "desired":
            slot["since"] = now_s
        ready = []
        if kind == "desired":  # a newer command: every older step still waiting goes now
            key = self._key_of(slot)
            ready += self._release(
                [k for k in sorted(self._pending) if k < key and self._pending[k]["desired"] is not None]
            )
        key = self._key_of(slot)
        if slot["desired"] is not None and slot["observed"] is not None and slot["predicted"] is not None:
            ready += self._release([key])
        return ready

    def due(self, now_s: float, timeout_s: float) -> list[Step]:
        """Steps whose desired command has waited longer than timeout_s (released incomplete)."""
        keys = [
            k
            for k in sorted(self._pending)
            if self._pending[k]["desired"] is not None and now_s - self._pending[k]["since"] >= timeout_s
        ]
        return self._release(keys)

    def _key_of(self, slot) -> int:
        return next(k for k, v in self._pending.items() if v is slot)

    def _release(self, keys) -> list[Step]:
        out = []
        for key in sorted(keys):
            s = self._pending.pop(key)
            out.append(Step(key, tuple(s["desired"]), s["observed"], s["predicted"]))
            self._last_ns = key
        if out:  # inputs of steps before the last released one can no longer be used
            for k in [k for k in self._pending if k <= self._last_ns + self.tolerance_ns]:
                del self._pending[k]
        return out

    @property
    def pending(self) -> int:
        """Steps with any input held."""
        return len(self._pending)

    @property
    def waiting(self) -> int:
        """Steps whose desired command is in but not yet released."""
        return sum(1 for v in self._pending.values() if v["desired"] is not None)
