"""`ros2 run lbd_recorder recover BAG` (also `python -m lbd_recorder recover BAG`): rebuild
a bag that a SIGKILL or a power cut left without its MCAP footer and metadata.yaml.

mcap's StreamReader reads the file front to back and yields the records of every complete
chunk (a chunk is only emitted whole, so a torn last chunk is dropped, never half-read).
The schemas and channels travel inside the chunks, so each recovered topic keeps its type
and its embedded definition; the new bag is written by rosbags from a type store built
from those embedded definitions, which recomputes the RIHS01 type hashes.

What is touched (nothing else ever is):
- BAG a bag folder holding nothing but its bag (the .mcap file, metadata.yaml if any):
  the rebuilt bag takes its place once read back, and the damaged folder is kept beside
  it as BAG.damaged. A bag folder that holds anything else, a symbolic link, the current
  folder or one above it keep their place and content: the rebuilt bag is written beside
  as BAG.recovered.
- BAG a bare .mcap file: the rebuilt bag is the folder STEM.recovered beside the file,
  which is left as it is; a file STEM.mcap alone in a folder named STEM (the recorder's
  layout) is that bag folder.
- `-o OUT`: the rebuilt bag is OUT (which must not exist), BAG is left as it is.
Every result is built in a temporary folder beside it and renamed into place only when
complete; a failure removes that folder's files and nothing else. A bag its recorder is
still writing (the recorder holds a lock on the .mcap file, released when it ends, even
by SIGKILL) is refused.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import struct
import sys
from dataclasses import dataclass, field

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from .bag_writer import BagError, stamp_ros_distro, storage_file_in_use
from .outputs import OutputError, check_output

EXIT_OK, EXIT_NOTHING, EXIT_BAD_INPUT = 0, 1, 2


@dataclass
class Salvage:
    schemas: dict = field(default_factory=dict)  # id -> Schema
    channels: dict = field(default_factory=dict)  # id -> Channel
    messages: list = field(default_factory=list)  # (channel_id, log_time, data)
    complete_bytes: int = 0
    file_bytes: int = 0
    stop_reason: str = ""


def salvage_mcap(file: pathlib.Path) -> Salvage:
    """Every schema, channel and message of the complete records of an MCAP file."""
    out = Salvage(file_bytes=file.stat().st_size)
    with open(file, "rb") as fh:
        reader = StreamReader(fh, validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    out.schemas[record.id] = record
                elif isinstance(record, Channel):
                    out.channels[record.id] = record
                elif isinstance(record, Message):
                    out.messages.append((record.channel_id, record.log_time, record.data))
                out.complete_bytes = fh.tell()
            out.complete_bytes = out.file_bytes  # read to its end: nothing torn
        except (McapError, EOFError, ValueError, OSError, KeyError, struct.error) as exc:  # the torn tail
            out.stop_reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    return out


def _qos_from_metadata(metadata: dict):
    text = metadata.get("offered_qos_profiles", "")
    if not text:
        return []
    try:
        from rosbags.rosbag2.metadata import parse_qos

        return parse_qos(text)
    except Exception:
        return []


def _typestore_for(salvage: Salvage, source: str):
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for schema in salvage.schemas.values():
        if schema.encoding != "ros2msg":
            raise BagError(
                f"{source}: schema {schema.name} has encoding {schema.encoding!r}; "
                "only ros2msg definitions are supported"
            )
        try:
            types.update(get_types_from_msg(schema.data.decode(), schema.name))
        except Exception as exc:
            raise BagError(f"{source}: the embedded definition of {schema.name} can't be parsed: {exc}") from None
    # Embedded definitions win over the store's own (they are what the bag was written with).
    store.register({k: v for k, v in types.items() if k not in store.fielddefs})
    return store


def _finished_bag(path: pathlib.Path) -> bool:
    if not (path / "metadata.yaml").is_file():
        return False
    try:
        from rosbags.highlevel import AnyReader

        with AnyReader([path]):
            return True
    except Exception:
        return False


def _only_a_bag(folder: pathlib.Path, mcap_file: pathlib.Path) -> bool:
    """True when `folder` holds nothing but the bag of `mcap_file` and may be moved whole:
    not a link, not the current folder, one above it or the home folder."""
    if folder.is_symlink():
        return False
    resolved, cwd = folder.resolve(), pathlib.Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents or resolved == pathlib.Path.home().resolve():
        return False
    allowed = {mcap_file.name, "metadata.yaml"}
    return all(p.name in allowed and p.is_file() and not p.is_symlink() for p in folder.iterdir())


def _free_name(parent: pathlib.Path, name: str) -> pathlib.Path:
    """parent/name, or parent/name-1, -2 ... when taken."""
    path, i = parent / name, 1
    while path.exists() or path.is_symlink():
        path = parent / f"{name}-{i}"
        i += 1
    return path


@dataclass
class Plan:
    """What recover reads and where its result goes."""

    mcap_file: pathlib.Path
    target: pathlib.Path  # the rebuilt bag folder
    replaces: pathlib.Path | None = None  # a bag folder moved to `kept` for the result to take its place
    kept: pathlib.Path | None = None
    finished: bool = False  # a finished bag folder: nothing to do


def plan(bag, output=None) -> Plan:
    """Where recover reads and writes for `bag` (the rules in the module's docstring);
    BagError for a path that is not a bag, or an output that can't be created."""
    bag = pathlib.Path(bag)
    if not bag.exists():
        raise BagError(f"bag {bag}: no such file or folder")
    if bag.is_dir():
        files = sorted(bag.glob("*.mcap"))
        if not files:
            raise BagError(f"bag {bag}: no .mcap file in the folder")
        if len(files) > 1:
            raise BagError(
                f"bag {bag}: {len(files)} .mcap files ({', '.join(f.name for f in files)}); "
                "recover one file at a time"
            )
        mcap_file, folder = files[0], bag
    elif bag.is_file():
        mcap_file = bag
        parent = bag.resolve().parent
        folder = parent if parent.name == bag.stem and _only_a_bag(parent, bag) else None
    else:
        raise BagError(f"bag {bag}: not a file or folder")
    if storage_file_in_use(mcap_file):
        raise BagError(f"bag {mcap_file} is being recorded (its recorder holds it); stop the recorder first")
    if output is not None:
        out = pathlib.Path(output)
        if out.exists() or out.is_symlink():
            raise BagError(f"output {out} exists already")
        try:
            check_output(out, inputs=[bag], overwrite=False, label="output")
        except OutputError as exc:
            raise BagError(str(exc)) from None
        return Plan(mcap_file, out)
    if folder is not None and _finished_bag(folder):
        return Plan(mcap_file, folder, finished=True)
    if folder is not None and _only_a_bag(folder, mcap_file):
        return Plan(mcap_file, folder, replaces=folder, kept=_free_name(folder.parent, folder.name + ".damaged"))
    # beside the path as given (a link's result beside the link), '..' normalised away
    base = pathlib.Path(os.path.abspath(bag))
    base = base if bag.is_dir() else base.with_suffix("")
    return Plan(mcap_file, _free_name(base.parent, base.name + ".recovered"))


def _remove_build(root: pathlib.Path):
    """Remove a temporary build folder of ours: the files rosbags wrote in root/NAME, then
    the two folders; never a recursive delete."""
    if not root.is_dir():
        return
    for sub in root.iterdir():
        if sub.is_dir() and not sub.is_symlink():
            for f in sub.iterdir():
                f.unlink()
            sub.rmdir()
        else:
            sub.unlink()
    root.rmdir()


def _write_bag(target: pathlib.Path, salvage: Salvage, store) -> dict:
    """Write the salvaged records as a bag at `target` and read it back: {topic: count}."""
    try:
        writer = Writer(target, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
    except OSError as exc:
        raise BagError(f"can't create {target}: {exc.strerror or exc}") from None
    counts = {}
    try:
        conns = {}
        for cid, ch in sorted(salvage.channels.items()):
            schema = salvage.schemas.get(ch.schema_id)
            if schema is None:
                continue
            conns[cid] = writer.add_connection(
                ch.topic,
                schema.name,
                typestore=store,
                serialization_format=ch.message_encoding,
                offered_qos_profiles=_qos_from_metadata(ch.metadata),
            )
            counts[ch.topic] = 0
        for cid, log_time, data in salvage.messages:
            if cid in conns:
                writer.write(conns[cid], log_time, data)
                counts[salvage.channels[cid].topic] += 1
    finally:
        writer.close()
    stamp_ros_distro(target)
    from rosbags.highlevel import AnyReader

    with AnyReader([target], default_typestore=store) as reader:
        n = sum(1 for _ in reader.messages())
    if n != sum(counts.values()):
        raise BagError(f"rebuilt bag {target} reads back {n} messages, expected {sum(counts.values())}")
    return counts


def _salvage(mcap_file: pathlib.Path) -> Salvage:
    try:
        salvage = salvage_mcap(mcap_file)
    except OSError as exc:
        raise BagError(f"bag {mcap_file}: {exc.strerror or exc}") from None
    if not salvage.channels and not salvage.messages:
        raise BagError(
            f"bag {mcap_file}: no complete chunk to recover ({salvage.file_bytes} bytes, "
            f"{salvage.stop_reason or 'nothing readable'})"
        )
    return salvage


def _move_into_place(p: Plan, built: pathlib.Path):
    if p.replaces is None:
        built.rename(p.target)
        return
    p.replaces.rename(p.kept)
    try:
        built.rename(p.replaces)
    except OSError:
        p.kept.rename(p.replaces)  # put the original back
        raise


def recover(bag, output=None) -> dict:
    """Rebuild `bag` (a folder or an .mcap file) where `plan` says; returns a summary dict;
    BagError on bad input."""
    p = plan(bag, output)
    if p.finished:
        return {"bag": str(p.target), "status": "finished", "messages": None}
    build_root = p.target.parent / f".{p.target.name}.recovering-{os.getpid()}"
    try:  # first, so that a place that can't be written costs no reading
        build_root.mkdir(parents=True)
    except OSError as exc:
        raise BagError(f"can't create {p.target}: {exc.strerror or exc}") from None
    try:
        salvage = _salvage(p.mcap_file)
        counts = _write_bag(build_root / p.target.name, salvage, _typestore_for(salvage, str(p.mcap_file)))
        _move_into_place(p, build_root / p.target.name)
    except OSError as exc:
        raise BagError(f"can't write {p.target}: {exc.strerror or exc}") from None
    finally:
        _remove_build(build_root)
    return {
        "bag": str(p.target),
        "status": "recovered",
        "messages": sum(counts.values()),
        "topics": counts,
        "lost_bytes": salvage.file_bytes - salvage.complete_bytes,
        "damaged_kept_at": str(p.kept) if p.kept else None,
        "source": str(p.mcap_file),
        "stop_reason": salvage.stop_reason,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="recover", description="Rebuild a rosbag2 MCAP bag left unfinished by a crash.")
    ap.add_argument("bag", help="bag folder, or an .mcap file")
    ap.add_argument("-o", "--output", help="write the rebuilt bag folder here (must not exist); BAG is left as it is")
    args = ap.parse_args(argv)
    try:
        s = recover(args.bag, args.output)
    except BagError as exc:
        print(f"recover: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if s["status"] == "finished":
        print(f"recover: {s['bag']} is a finished bag; nothing to recover")
        return EXIT_OK
    topics = ", ".join(f"{t} {c}" for t, c in s["topics"].items())
    kept = (
        f"; damaged original kept as {s['damaged_kept_at']}"
        if s["damaged_kept_at"]
        else f"; {s['source']} left as it is"
    )
    tail = f"dropped the unfinished tail of {s['lost_bytes']} bytes" if s["lost_bytes"] else "the file was complete"
    print(f"recover: rebuilt {s['bag']}: {s['messages']} messages ({topics}); {tail}{kept}")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
