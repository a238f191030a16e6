"""A BagWriter driven from its own thread, for the recorder node.

rclpy turns SIGINT into a KeyboardInterrupt in the main thread, at whatever bytecode is
running; rosbags' writer is pure Python, so an interrupt in the middle of a record (its
opcode and length written, not yet its payload) leaves a chunk that no reader can parse,
in a bag that is otherwise finished cleanly. Here every write, chunk flush and the final
close run in one writer thread, which never sees a KeyboardInterrupt: the executor's
callbacks only hand messages over (a queue put), so a Ctrl-C can at most drop the one
message being handed over at that instant. The thread also closes chunks on time
(chunk_period_s) while the executor is busy. Errors (a full disk) are kept and raised on
the caller's next call, as a BagError naming the bag.

The queue is bounded in bytes (`max_queue_bytes`): when the disk can't keep up, a message
that does not fit is dropped and counted per topic (`dropped`), instead of the memory
growing until the process is killed and every message not yet written is lost with it.
"""

from __future__ import annotations

import queue
import threading

from .bag_writer import BagError, BagWriter

POLL_S = 0.05  # chunk age check when no message comes
DEFAULT_MAX_QUEUE_BYTES = 256 * 2**20  # ~37 s of the 320x240 camera at 30 Hz


class ThreadedBagWriter:
    def __init__(self, bag: BagWriter, max_queue_bytes: int = DEFAULT_MAX_QUEUE_BYTES):
        self.bag = bag
        self._q = queue.SimpleQueue()
        self._error = None
        self._thread = None
        self.max_queue_bytes = int(max_queue_bytes)
        self._queued_bytes = 0
        self._bytes_lock = threading.Lock()
        self.dropped = {}  # topic -> messages the full queue could not take

    # -- the caller's side
    @property
    def path(self):
        return self.bag.path

    @property
    def counts(self):
        return dict(self.bag.counts)

    @property
    def is_open(self) -> bool:
        return self.bag.is_open and self._error is None

    def open(self) -> "ThreadedBagWriter":
        self.bag.open()
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()
        return self

    def _check(self):
        if self._error is not None:
            raise self._error

    def _call(self, fn):
        self._check()
        done, box = threading.Event(), {}
        self._q.put(("call", fn, done, box))
        done.wait()
        if "error" in box:
            raise box["error"]
        return box.get("result")

    def add_topic(self, topic, msgtype, offered_qos_profiles=()):
        return self._call(lambda: self.bag.add_topic(topic, msgtype, offered_qos_profiles))

    def write(self, topic, timestamp_ns, cdr, always: bool = False) -> bool:
        """Hand a message over; False (and counted in `dropped`) when the queue is full,
        unless `always` (an episode mark: a few bytes that must never be lost)."""
        self._check()
        size = len(cdr)
        with self._bytes_lock:
            if not always and self._queued_bytes + size > self.max_queue_bytes:
                self.dropped[topic] = self.dropped.get(topic, 0) + 1
                return False
            self._queued_bytes += size
        self._q.put(("write", topic, int(timestamp_ns), bytes(cdr)))
        return True

    def set_custom_data(self, key: str, value: str):
        """A key of metadata.yaml's custom_data, written when the bag is finished."""
        self.bag.custom_data[key] = str(value)

    def flush_chunk(self):
        """Everything handed over so far is on disk (fsync requested) when this returns."""
        return self._call(self.bag.flush_chunk)

    def poll(self):
        self._check()

    def finish(self):
        """Drain the queue, stop the thread, finish the bag (footer, metadata.yaml)."""
        if self._thread is not None:
            self._q.put(("stop",))
            self._thread.join()
            self._thread = None
        self._check()
        self.bag.finish()

    def abort(self):
        if self._thread is not None:
            self._q.put(("stop",))
            self._thread.join()
            self._thread = None
        self.bag.abort()

    # -- the writer thread
    def _run(self):
        while True:
            try:
                item = self._q.get(timeout=POLL_S)
            except queue.Empty:
                item = None
            try:
                if item is None:
                    if self._error is None:
                        self.bag.poll()
                elif item[0] == "write":
                    with self._bytes_lock:
                        self._queued_bytes -= len(item[3])
                    if self._error is None:
                        self.bag.write(*item[1:])
                elif item[0] == "call":
                    _, fn, done, box = item
                    try:
                        if self._error is not None:
                            raise self._error
                        box["result"] = fn()
                    except BaseException as exc:  # handed back to the caller
                        box["error"] = exc
                    finally:
                        done.set()
                elif item[0] == "stop":
                    return
            except BagError as exc:
                self._error = exc
