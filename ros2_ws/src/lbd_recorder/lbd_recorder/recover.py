"""`ros2 run lbd_recorder recover BAG` (also `python -m lbd_recorder recover BAG`): rebuild
a bag that a SIGKILL or a power cut left without its MCAP footer and metadata.yaml.

mcap's StreamReader reads the file front to back and yields the records of every complete
chunk (a chunk is only emitted whole, so a torn last chunk is dropped, never half-read).
The schemas and channels travel inside the chunks, so each recovered topic keeps its type
and its embedded definition; the new bag is written by rosbags from a type store built
from those embedded definitions, which recomputes the RIHS01 type hashes. The rebuilt bag
replaces BAG only after it has been read back; the damaged folder is kept beside it as
BAG.damaged (nothing is deleted).
"""
from __future__ import annotations

import argparse
import os
import pathlib
import shutil
import sys
from dataclasses import dataclass, field

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from .bag_writer import BagError

EXIT_OK, EXIT_NOTHING, EXIT_BAD_INPUT = 0, 1, 2


@dataclass
class Salvage:
    schemas: dict = field(default_factory=dict)        # id -> Schema
    channels: dict = field(default_factory=dict)       # id -> Channel
    messages: list = field(default_factory=list)       # (channel_id, log_time, data)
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
        except (McapError, EOFError, ValueError, OSError, KeyError) as exc:   # the torn tail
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
            raise BagError(f"{source}: schema {schema.name} has encoding {schema.encoding!r}; "
                           "only ros2msg definitions are supported")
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


def recover(bag, output=None) -> dict:
    """Rebuild `bag` (a folder or its .mcap file). With output=None the rebuilt bag takes
    the folder's place and the damaged folder is kept as BAG.damaged; else it is written
    to `output` (which must not exist). Returns a summary dict; BagError on bad input."""
    bag = pathlib.Path(bag)
    if not bag.exists():
        raise BagError(f"bag {bag}: no such file or folder")
    if bag.is_dir():
        files = sorted(bag.glob("*.mcap"))
        if not files:
            raise BagError(f"bag {bag}: no .mcap file in the folder")
        if len(files) > 1:
            raise BagError(f"bag {bag}: {len(files)} .mcap files ({', '.join(f.name for f in files)}); "
                           "recover one file at a time")
        mcap_file, folder = files[0], bag
    else:
        mcap_file, folder = bag, bag.parent
    if bag.is_dir() and output is None and _finished_bag(bag):
        return {"bag": str(bag), "status": "finished", "messages": None}
    try:
        salvage = salvage_mcap(mcap_file)
    except OSError as exc:
        raise BagError(f"bag {mcap_file}: {exc.strerror or exc}") from None
    if not salvage.channels and not salvage.messages:
        raise BagError(f"bag {mcap_file}: no complete chunk to recover ({salvage.file_bytes} bytes, "
                       f"{salvage.stop_reason or 'nothing readable'})")
    store = _typestore_for(salvage, str(mcap_file))

    if output is None:
        tmp_root = folder.parent / f".{folder.name}.recovering-{os.getpid()}"
        target = tmp_root / folder.name
    else:
        tmp_root, target = None, pathlib.Path(output)
        if target.exists():
            raise BagError(f"output {target} exists already")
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
            conns[cid] = writer.add_connection(ch.topic, schema.name, typestore=store,
                                               serialization_format=ch.message_encoding,
                                               offered_qos_profiles=_qos_from_metadata(ch.metadata))
            counts[ch.topic] = 0
        for cid, log_time, data in salvage.messages:
            if cid in conns:
                writer.write(conns[cid], log_time, data)
                counts[salvage.channels[cid].topic] += 1
    finally:
        writer.close()
    # Read it back before it replaces anything.
    from rosbags.highlevel import AnyReader
    with AnyReader([target], default_typestore=store) as reader:
        n = sum(1 for _ in reader.messages())
    if n != sum(counts.values()):
        raise BagError(f"rebuilt bag {target} reads back {n} messages, expected {sum(counts.values())}")
    kept = None
    if output is None:
        kept = folder.with_name(folder.name + ".damaged")
        i = 1
        while kept.exists():
            kept = folder.with_name(f"{folder.name}.damaged-{i}")
            i += 1
        folder.rename(kept)
        target.rename(folder)
        shutil.rmtree(tmp_root)          # the now-empty temporary folder we made
        target = folder
    return {"bag": str(target), "status": "recovered", "messages": sum(counts.values()), "topics": counts,
            "lost_bytes": salvage.file_bytes - salvage.complete_bytes, "damaged_kept_at": str(kept) if kept else None,
            "stop_reason": salvage.stop_reason}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="recover", description="Rebuild a rosbag2 MCAP bag left unfinished by a crash.")
    ap.add_argument("bag", help="bag folder (or its .mcap file)")
    ap.add_argument("-o", "--output", help="write the rebuilt bag here instead of replacing BAG "
                                           "(the damaged folder is then left untouched)")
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
    kept = f"; damaged original kept as {s['damaged_kept_at']}" if s["damaged_kept_at"] else ""
    print(f"recover: rebuilt {s['bag']}: {s['messages']} messages ({topics}); "
          f"dropped the unfinished tail of {s['lost_bytes']} bytes{kept}")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
