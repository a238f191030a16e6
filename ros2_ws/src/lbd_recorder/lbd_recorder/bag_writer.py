"""Writing rosbag2 bags with MCAP storage from serialized (CDR) messages, losing nothing.

Shaped like mcap_ros2's writer: an options object, open/write/finish, a context manager,
a finish() that is safe to call twice, nanosecond timestamps. The MCAP framing, the
metadata.yaml and the RIHS01 type hashes are rosbags'; this module adds

- the project's message definitions in the type store;
- chunks bounded in time: a chunk is closed, flushed and fsync'ed once its first message
  is `chunk_period_s` old (rosbags alone closes a chunk per MiB, which at 10 Hz of
  proximity is minutes of data), so a SIGKILL or a power cut loses at most the last
  chunk and `recover` rebuilds the rest;
- an overwrite that only ever removes a finished bag (metadata.yaml and the storage files
  it lists, nothing else in the folder), never an arbitrary folder;
- one-line BagErrors for paths that can't be written (unwritable, non-directory parent,
  full disk) instead of tracebacks;
- an exclusive flock on the .mcap file while it is written (until metadata.yaml is in
  place), which `recover` checks so it never rebuilds a bag under a live recorder; the
  kernel drops it when the process dies, so a crashed recorder's bag is recoverable;
- `custom_data` for metadata.yaml (the recorder's lost-message counts).
"""

from __future__ import annotations

import fcntl
import os
import pathlib
import threading
import time
from dataclasses import dataclass, field

import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

DEFAULT_CHUNK_PERIOD_S = 0.5  # chunks bounded in time (<= 1 s): what a SIGKILL can lose


class BagError(RuntimeError):
    pass


def project_typestore(msg_dirs=()):
    """The Jazzy type store plus every .msg under msg_dirs (e.g. share/khepera_msgs/msg)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for d in msg_dirs:
        d = pathlib.Path(d)
        pkg = d.parent.name
        for f in sorted(d.glob("*.msg")):
            types.update(get_types_from_msg(f.read_text(), f"{pkg}/msg/{f.stem}"))
    if types:
        store.register(types)
    return store


def khepera_msg_dirs():
    """share/<pkg>/msg folders of the project's interface packages, via the ament index."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    dirs = []
    for pkg in ("khepera_msgs",):
        try:
            dirs.append(pathlib.Path(get_package_share_directory(pkg)) / "msg")
        except PackageNotFoundError:
            pass
    return dirs


def _os_reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


# rosbags writes `ros_distro: rosbags` into metadata.yaml; rosbag2 writes the distro the bag
# was recorded under, which `ros2 bag info` prints. Ours are recorded under Jazzy (the only
# distro this stack is built for) unless ROS_DISTRO says otherwise.
ROS_DISTRO_DEFAULT = "jazzy"


def stamp_ros_distro(bag_dir) -> None:
    """Rewrite metadata.yaml's `ros_distro` from rosbags' placeholder to the recording distro."""
    meta = pathlib.Path(bag_dir) / "metadata.yaml"
    text = meta.read_text(encoding="utf-8")
    distro = os.environ.get("ROS_DISTRO") or ROS_DISTRO_DEFAULT
    new = text.replace("ros_distro: rosbags", f"ros_distro: {distro}", 1)
    if new != text:
        tmp = meta.with_name(".metadata.yaml.tmp")
        tmp.write_text(new, encoding="utf-8")
        os.replace(tmp, meta)  # never a half-written metadata.yaml


def lock_storage_file(file) -> int:
    """An exclusive flock on `file` held through its own descriptor (returned; close it
    to release). The kernel drops it when the process dies, SIGKILL included, so a
    crashed recorder's bag is recoverable at once while a live one is refused."""
    fd = os.open(file, os.O_RDONLY | os.O_CLOEXEC)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise
    return fd


def storage_file_in_use(file) -> bool:
    """True while a BagWriter (a recorder) holds `file`'s lock."""
    try:
        fd = os.open(file, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    except OSError:
        return False  # a file system without flock: nothing to say
    finally:
        os.close(fd)


def bag_files(path: pathlib.Path) -> list[pathlib.Path]:
    """The files that make up the finished rosbag2 bag in folder `path` (metadata.yaml and
    the storage files it lists); BagError when `path` is anything else."""
    meta = path / "metadata.yaml"
    if not meta.is_file():
        raise BagError(f"{path} is not a rosbag2 bag (no metadata.yaml); refusing to replace it")
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        listed = [str(p) for p in info["relative_file_paths"]]
    except Exception:
        raise BagError(f"{path}/metadata.yaml is not a rosbag2 metadata file; refusing to replace {path}") from None
    files = [meta]
    for rel in listed:
        f = path / rel
        if pathlib.PurePath(rel).name != rel or not f.is_file() or f.is_symlink():
            raise BagError(
                f"{path}/metadata.yaml lists {rel!r}, which is not a storage file in the bag; "
                f"refusing to replace {path}"
            )
        files.append(f)
    others = sorted(p.name for p in path.iterdir() if p not in files)
    if others:
        shown = ", ".join(others[:5]) + (", ..." if len(others) > 5 else "")
        raise BagError(f"{path} holds files that are not part of its bag ({shown}); refusing to replace it")
    return files


def remove_bag(path) -> None:
    """Remove the finished bag in folder `path`, file by file; anything else is refused."""
    path = pathlib.Path(path)
    if path.is_symlink():
        raise BagError(f"{path} is a symbolic link; refusing to replace it")
    resolved = path.resolve()
    cwd = pathlib.Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents or resolved == pathlib.Path.home().resolve():
        raise BagError(f"{path} is the current folder, one above it or the home folder; refusing to replace it")
    if not path.is_dir():
        raise BagError(f"{path} exists and is not a folder; refusing to replace it")
    files = bag_files(path)
    try:
        for f in files:
            f.unlink()
        path.rmdir()
    except OSError as exc:
        raise BagError(f"can't remove the old bag {path}: {_os_reason(exc)}") from None


class _Syncer:
    """One background thread that fsyncs the bag file whenever asked (os.fsync releases
    the GIL, so the recorder's executor goes on receiving while the disk catches up).
    An fsync error is kept and raised by the next check()."""

    def __init__(self, fd: int):
        self.fd = fd
        self.error = None
        self._wake = threading.Event()
        self._quit = False
        self._thread = threading.Thread(target=self._run, name="bag-fsync", daemon=True)
        self._thread.start()

    def _run(self):
        while True:
            self._wake.wait()
            self._wake.clear()
            try:
                os.fsync(self.fd)
            except OSError as exc:
                self.error = exc
            if self._quit:
                return

    def request(self):
        self._wake.set()

    def check(self):
        if self.error is not None:
            raise self.error

    def stop(self):
        self._quit = True
        self._wake.set()
        self._thread.join()


@dataclass
class BagWriterOptions:
    path: pathlib.Path
    overwrite: bool = False
    msg_dirs: tuple = field(default_factory=tuple)
    chunk_period_s: float = DEFAULT_CHUNK_PERIOD_S
    fsync: bool = True


class BagWriter:
    def __init__(self, options: BagWriterOptions, clock=time.monotonic):
        self.options = options
        self.path = pathlib.Path(options.path)
        self._writer = None
        self._connections = {}
        self.counts = {}
        self.chunks_flushed = 0
        self._chunk_opened_at = None  # clock() at the first message of the pending chunk
        self._clock = clock
        self._store = project_typestore(options.msg_dirs)
        self._syncer = None
        self._lock_fd = None
        self.custom_data = {}  # written into metadata.yaml's custom_data at finish

    @property
    def typestore(self):
        return self._store

    def open(self) -> "BagWriter":
        path = self.path
        if path.exists() or path.is_symlink():
            if not self.options.overwrite:
                raise BagError(f"bag {path} exists already (set overwrite to replace it)")
            remove_bag(path)
        parent = path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise BagError(f"can't create bag {path}: {parent} is not a folder") from None
        except OSError as exc:
            raise BagError(f"can't create bag {path}: {parent}: {_os_reason(exc)}") from None
        if not parent.is_dir():
            raise BagError(f"can't create bag {path}: {parent} is not a folder")
        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        try:
            writer.open()
        except OSError as exc:
            raise BagError(f"can't create bag {path}: {_os_reason(exc)}") from None
        except Exception as exc:  # rosbags' WriterError for a folder that appeared meanwhile
            raise BagError(f"can't create bag {path}: {exc}") from None
        self._writer = writer
        try:
            self._lock_fd = lock_storage_file(writer.storage.path)
        except OSError:
            self._lock_fd = None  # no flock on this file system: recover can't tell
        if self.options.fsync:
            self._syncer = _Syncer(writer.storage.bio.fileno())
        return self

    def _unlock(self):
        fd, self._lock_fd = self._lock_fd, None
        if fd is not None:
            os.close(fd)

    @property
    def is_open(self) -> bool:
        return self._writer is not None

    def add_topic(self, topic: str, msgtype: str, offered_qos_profiles=()):
        """msgtype like 'khepera_msgs/msg/Proximity'."""
        if self._writer is None:
            raise BagError("bag writer is not open")
        if topic in self._connections:
            return
        if msgtype not in self._store.fielddefs:
            raise BagError(f"topic {topic}: type {msgtype} is unknown to the bag's type store")
        self._guard(
            lambda: self._connections.__setitem__(
                topic,
                self._writer.add_connection(
                    topic, msgtype, typestore=self._store, offered_qos_profiles=list(offered_qos_profiles)
                ),
            )
        )
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, cdr: bytes):
        if topic not in self._connections:
            raise BagError(f"topic {topic} was never added")
        if self._writer is None:
            raise BagError("bag writer is not open")
        self._guard(lambda: self._writer.write(self._connections[topic], int(timestamp_ns), cdr))
        self.counts[topic] += 1
        if self._chunk_opened_at is None:
            self._chunk_opened_at = self._clock()
        self.poll()

    def poll(self):
        """Close the pending chunk once its first message is chunk_period_s old; call it
        often (the recorder does from a timer) so that quiet topics are bounded too."""
        if self._chunk_opened_at is not None and self._clock() - self._chunk_opened_at >= self.options.chunk_period_s:
            self.flush_chunk()

    def flush_chunk(self):
        """Write the pending chunk to disk now (and fsync it)."""
        if self._writer is None or self._chunk_opened_at is None:
            return
        storage = self._writer.storage

        def flush():
            if self._syncer is not None:
                self._syncer.check()
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
            if self._syncer is not None:
                self._syncer.request()  # fsync in the background: the executor keeps receiving

        self._guard(flush)
        self._chunk_opened_at = None
        self.chunks_flushed += 1

    def _guard(self, fn):
        try:
            fn()
        except OSError as exc:
            self.abort()
            raise BagError(
                f"writing bag {self.path} failed: {_os_reason(exc)}; the chunks written so far "
                f"can be rebuilt with: ros2 run lbd_recorder recover {self.path}"
            ) from None

    def _stop_syncer(self):
        syncer, self._syncer = self._syncer, None
        if syncer is not None:
            syncer.stop()
            syncer.check()

    def abort(self):
        """Stop writing without a footer (what a crash leaves; `recover` rebuilds it)."""
        try:
            self._stop_syncer()
        except OSError:
            pass
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.abort()
            except OSError:
                pass
        self._unlock()

    def finish(self):
        """Close the bag (writes the MCAP footer and metadata.yaml); safe to call twice."""
        if self._writer is not None:
            writer = self._writer
            try:
                self._stop_syncer()
                for key, value in self.custom_data.items():
                    writer.set_custom_data(key, str(value))
                writer.close()
                stamp_ros_distro(self.path)
            except OSError as exc:
                self._writer = writer
                self.abort()
                raise BagError(
                    f"finishing bag {self.path} failed: {_os_reason(exc)}; rebuild it with: "
                    f"ros2 run lbd_recorder recover {self.path}"
                ) from None
            self._writer = None
            self._unlock()  # only once metadata.yaml is in place

    close = finish

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.finish()
