"""`ros2 topic | node | param | service | interface | bag | launch` on rclpy.

Output is shaped like ros2cli's (Jazzy) so that documented commands and habits carry
over; differences are listed in the package README. Exit codes: 0 done, 1 failed
(e.g. a node that is not there, a refused parameter), 2 bad usage or bad values (a field
or parameter value that its type can't hold), 15 ended by SIGTERM (ros2cli's code).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import time

from .base import SIGTERM_EXIT, USAGE_EXIT, CliError, UsageError, _cli, _discover, _print
from .param_verbs import param_describe, param_dump, param_get, param_list, param_load, param_set

BW_WINDOW = 100  # ros2cli's `topic bw` default window, messages


# --- topic -----------------------------------------------------------------------------------
def _qos_for(cli, topic):
    """A subscription QoS compatible with every publisher (ros2cli's choice): reliable and/or
    transient local only when all publishers offer it."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    infos = cli.node.get_publishers_info_by_topic(topic)
    reliable = bool(infos) and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=10,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _resolve_type(cli, topic, given, wait_s=5.0):
    from .messages import get_interface

    if given:
        return given, get_interface(given)
    if not cli.wait_until(lambda: cli.topic_types(topic), wait_s):
        raise CliError(
            f"WARNING: topic [{topic}] does not appear to be published yet\n"
            f"Could not determine the type for the passed topic"
        )
    name = cli.topic_types(topic)[0]
    return name, get_interface(name)


def _print_names(node_name, graph_query, count, show_types, args=None):
    """`topic list` and `service list`: the settled graph's (name, types) pairs, as
    ros2cli prints them (a count, names, or names with their types)."""
    with _cli(node_name) as cli:
        entries = _discover(cli, args, graph_query(cli))
    if count:
        _print(str(len(entries)))
        return 0
    for name, types in entries:
        _print(f"{name} [{', '.join(types)}]" if show_types else name)
    return 0


def topic_list(args):
    return _print_names("topic_list", lambda cli: cli.topics, args.count_topics, args.show_types, args)


def topic_info(args):
    with _cli("topic_info") as cli:
        _discover(
            cli,
            args,
            lambda: (
                len(cli.node.get_publishers_info_by_topic(args.topic_name)),
                len(cli.node.get_subscriptions_info_by_topic(args.topic_name)),
            ),
            until=lambda: cli.topic_types(args.topic_name),
            minimum=0.5,
        )
        types = cli.topic_types(args.topic_name)
        if not types:
            raise CliError(f"Unknown topic '{args.topic_name}'")
        pubs = cli.node.get_publishers_info_by_topic(args.topic_name)
        subs = [s for s in cli.node.get_subscriptions_info_by_topic(args.topic_name) if not s.node_name.startswith("_")]
    _print(f"Type: {types[0]}")
    if args.verbose:
        _print()
    _print(f"Publisher count: {len(pubs)}")
    if args.verbose:
        _print()
        for p in pubs:
            _print(_endpoint_text(p))
    _print(f"Subscription count: {len(subs)}")
    if args.verbose:
        _print()
        for s in subs:
            _print(_endpoint_text(s))
    return 0


def _endpoint_text(info):
    q = info.qos_profile
    name = lambda v: getattr(v, "name", str(v)).upper()  # noqa: E731
    return (
        f"Node name: {info.node_name}\nNode namespace: {info.node_namespace}\nTopic type: {info.topic_type}\n"
        f"Endpoint type: {name(info.endpoint_type)}\nQoS profile:\n  Reliability: {name(q.reliability)}\n"
        f"  History (Depth): {name(q.history)} ({q.depth})\n  Durability: {name(q.durability)}\n"
    )


def topic_type(args):
    """Each type of the topic on a line (ros2cli); an unknown topic: exit 1."""
    with _cli("topic_type") as cli:
        types = _discover(
            cli,
            args,
            lambda: cli.topic_types(args.topic_name),
            until=lambda: cli.topic_types(args.topic_name),
            minimum=0.5,
        )
    if not types:
        raise CliError(f"Unknown topic '{args.topic_name}'")
    for t in types:
        _print(t)
    return 0


def _full_type(name):
    """'pkg/Name' -> 'pkg/msg/Name' (the graph names types in full)."""
    parts = name.strip("/").split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def topic_find(args):
    """The topics of one type, one a line, or their count with -c (ros2cli)."""
    wanted = _full_type(args.topic_type)
    with _cli("topic_find") as cli:
        entries = _discover(cli, args, lambda: cli.topics(include_hidden=args.include_hidden_topics))
    found = [name for name, types in entries if wanted in types]
    if args.count_topics:
        _print(str(len(found)))
        return 0
    for name in found:
        _print(name)
    return 0


def bandwidth_text(samples, now):
    """ros2cli's `topic bw` report for (receive time s, size B) samples, or None (< 2)."""
    if len(samples) < 2:
        return None
    sizes = [size for _t, size in samples]
    per_s = sum(sizes) / max(now - samples[0][0], 1e-9)
    unit, div = ("B", 1.0) if per_s < 1e3 else ("KB", 1e3) if per_s < 1e6 else ("MB", 1e6)
    fmt = lambda v: f"{v / div:.2f} {unit}"  # noqa: E731
    return (
        f"{fmt(per_s)}/s from {len(sizes)} messages\n"
        f"\tMessage size mean: {fmt(sum(sizes) / len(sizes))} min: {fmt(min(sizes))} max: {fmt(max(sizes))}"
    )


def topic_bw(args):
    """Received bytes per second over the last `window` messages (serialized sizes),
    reported once a second as ros2cli does."""
    import collections

    if args.window < 1:
        raise UsageError(f"ros2 topic bw: --window must be a positive integer, got {args.window}")
    samples = collections.deque(maxlen=args.window)
    with _cli("topic_bw") as cli, contextlib.suppress(KeyboardInterrupt):
        _name, cls = _resolve_type(cli, args.topic, None)
        cli.wait_until(lambda: cli.node.get_publishers_info_by_topic(args.topic), 5.0)
        cli.node.create_subscription(
            cls,
            args.topic,
            lambda data: samples.append((time.monotonic(), len(data))),
            _qos_for(cli, args.topic),
            raw=True,
        )
        _print(f"Subscribed to [{args.topic}]")
        next_report = time.monotonic() + 1.0
        while True:
            cli.spin_once(0.05)
            if time.monotonic() >= next_report:
                next_report += 1.0
                text = bandwidth_text(list(samples), time.monotonic())
                if text:
                    _print(text)
    return 0


QOS_ARGS = ("qos_profile", "qos_depth", "qos_history", "qos_reliability", "qos_durability")


def _qos_from_args(args, default_profile):
    """ros2cli's QoS options: a preset (--qos-profile) with each --qos-* overriding it;
    None where none was given."""
    from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSPresetProfiles, QoSProfile, QoSReliabilityPolicy

    if all(getattr(args, k, None) is None for k in QOS_ARGS):
        return None
    base = QoSPresetProfiles.get_from_short_key(args.qos_profile or default_profile)
    profile = QoSProfile(
        history=base.history, depth=base.depth, reliability=base.reliability, durability=base.durability
    )
    if args.qos_history:
        profile.history = QoSHistoryPolicy.get_from_short_key(args.qos_history)
    if args.qos_reliability:
        profile.reliability = QoSReliabilityPolicy.get_from_short_key(args.qos_reliability)
    if args.qos_durability:
        profile.durability = QoSDurabilityPolicy.get_from_short_key(args.qos_durability)
    if args.qos_depth is not None:
        if args.qos_depth < 0:
            raise UsageError(f"--qos-depth must be >= 0, got {args.qos_depth}")
        profile.depth = args.qos_depth
    elif profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL and profile.depth == 0:
        profile.depth = 1
    return profile


def topic_echo(args):
    from .messages import message_to_yaml

    received = [0]
    with _cli("topic_echo") as cli, contextlib.suppress(KeyboardInterrupt):
        _type_name, cls = _resolve_type(cli, args.topic_name, args.message_type)
        cli.wait_until(lambda: cli.node.get_publishers_info_by_topic(args.topic_name), 5.0)
        qos = _qos_from_args(args, "sensor_data") or _qos_for(cli, args.topic_name)
        truncate = None if args.full_length else args.truncate_length

        def on_msg(msg):
            if args.field:
                for part in args.field.split("."):
                    if not hasattr(msg, part):
                        raise CliError(f"Invalid field '{args.field}': message has no field '{part}'")
                    msg = getattr(msg, part)
            from .messages import is_message

            if is_message(msg):
                text = message_to_yaml(msg, truncate, args.no_arr, args.no_str, args.flow_style)
            else:
                import yaml
                from .messages import _plain

                text = yaml.safe_dump(_plain(msg, truncate, args.no_arr, args.no_str), default_flow_style=False)
                text = text[: -len("...\n")] if text.endswith("...\n") else text
            sys.stdout.write(text + "---\n")
            sys.stdout.flush()
            received[0] += 1

        cli.node.create_subscription(cls, args.topic_name, on_msg, qos)
        limit = 1 if args.once else None
        # --timeout as ros2cli's echo has it: stop after N s whether or not anything came (exit 0).
        deadline = None if args.timeout is None else time.monotonic() + args.timeout
        while (limit is None or received[0] < limit) and (deadline is None or time.monotonic() < deadline):
            cli.spin_once(0.1 if deadline is None else max(0.0, min(0.1, deadline - time.monotonic())))
    return 0


def topic_hz(args):
    """Rate over the last `window` arrivals (receive times), reported once a second."""
    import collections

    stamps = collections.deque(maxlen=max(args.window, 1) + 1)
    with _cli("topic_hz") as cli, contextlib.suppress(KeyboardInterrupt):
        _name, cls = _resolve_type(cli, args.topic_name, None)
        cli.wait_until(lambda: cli.node.get_publishers_info_by_topic(args.topic_name), 5.0)
        qos = _qos_for(cli, args.topic_name)
        cli.node.create_subscription(cls, args.topic_name, lambda _m: stamps.append(time.monotonic()), qos, raw=True)
        next_report = time.monotonic() + 1.0
        last_seen = None
        while True:
            cli.spin_once(0.05)
            if time.monotonic() < next_report:
                continue
            next_report += 1.0
            if len(stamps) < 2 or stamps[-1] == last_seen:
                _print("no new messages")
                continue
            last_seen = stamps[-1]
            window = list(stamps)
            gaps = [b - a for a, b in zip(window, window[1:])]
            mean = sum(gaps) / len(gaps)
            std = math.sqrt(sum((g - mean) ** 2 for g in gaps) / len(gaps))
            _print(
                f"average rate: {1.0 / mean:.3f}\n\tmin: {min(gaps):.3f}s max: {max(gaps):.3f}s "
                f"std dev: {std:.5f}s window: {len(window)}"
            )
    return 0


def topic_pub(args):
    from .messages import get_interface, message_from_yaml

    cls = get_interface(args.message_type)
    msg = message_from_yaml(cls, args.values)  # every field checked before any node starts
    _qos_from_args(args, "default")  # ... and the QoS options
    with _cli("topic_pub") as cli, contextlib.suppress(KeyboardInterrupt):
        qos = _qos_from_args(args, "default")
        if qos is None:
            from rclpy.qos import QoSPresetProfiles

            qos = QoSPresetProfiles.get_from_short_key("default")
        pub = cli.node.create_publisher(cls, args.topic_name, qos)
        times = 1 if args.once else args.times
        wait = args.wait_matching_subscriptions
        if wait is None:
            wait = 1 if times else 0
        if wait:
            cli.wait_until(lambda: pub.get_subscription_count() >= wait, 10.0)
        _print("publisher: beginning loop")
        count = 0
        period = 1.0 / args.rate if args.rate > 0 else None
        next_t = time.monotonic()
        while times == 0 or count < times:
            count += 1
            pub.publish(msg)
            _print(f"publishing #{count}: {msg!r}\n")
            if times and count >= times:
                break
            if period is None:
                break
            next_t += period
            while time.monotonic() < next_t:
                cli.spin_once(min(0.05, max(0.0, next_t - time.monotonic())))
        if args.once or times:
            cli.spin_for(0.3)  # let reliable delivery finish before the participant goes
    return 0


# --- node ----------------------------------------------------------------------------------
def node_list(args):
    with _cli("node_list") as cli:
        names = _discover(cli, args, lambda: cli.nodes(include_hidden=args.all))
    if args.count_nodes:
        _print(str(len(names)))
        return 0
    for n in names:
        _print(n)
    return 0


def node_info(args):
    from .graph import split_node_name

    full = "/" + args.node_name.lstrip("/")
    with _cli("node_info") as cli:
        if args.spin_time is not None:
            cli.spin_for(args.spin_time)
        if full not in cli.nodes(include_hidden=True) and (args.spin_time is not None or not cli.wait_for_node(full)):
            raise CliError(f"Unable to find node '{args.node_name}'")
        name, ns = split_node_name(full)
        g = cli.node

        def snapshot():
            return (
                g.get_subscriber_names_and_types_by_node(name, ns),
                g.get_publisher_names_and_types_by_node(name, ns),
                g.get_service_names_and_types_by_node(name, ns),
                g.get_client_names_and_types_by_node(name, ns),
            )

        subs, pubs, servers, clients = snapshot() if args.spin_time is not None else cli.settle(snapshot, minimum=0.5)
    _print(full)
    for title, items in (
        ("Subscribers", subs),
        ("Publishers", pubs),
        ("Service Servers", servers),
        ("Service Clients", clients),
        ("Action Servers", []),
        ("Action Clients", []),
    ):
        _print(f"  {title}:")
        for topic, types in sorted(items):
            _print(f"    {topic}: {', '.join(types)}")
    return 0


# --- service ---------------------------------------------------------------------------------
def service_list(args):
    return _print_names("service_list", lambda cli: cli.services, args.count_services, args.show_types)


def service_type(args):
    with _cli("service_type") as cli:
        cli.wait_until(lambda: dict(cli.services(include_hidden=True)).get(args.service_name), 5.0)
        types = dict(cli.services(include_hidden=True)).get(args.service_name)
    if not types:
        raise CliError(f"Unknown service '{args.service_name}'")
    for t in types:
        _print(t)
    return 0


def service_call(args):
    from .messages import get_interface, set_message_fields
    import yaml

    srv = get_interface(args.service_type, "srv")
    try:
        values = yaml.safe_load(args.values) if args.values else {}
    except yaml.YAMLError as exc:
        raise UsageError(f"the request values are not valid YAML: {exc}") from None
    request = set_message_fields(srv.Request(), values or {})  # a bad field: InterfaceError, exit 2
    with _cli("service_call") as cli, contextlib.suppress(KeyboardInterrupt):
        client = cli.node.create_client(srv, args.service_name)
        if not client.service_is_ready():
            _print("waiting for service to become available...")
            cli.wait_until(client.service_is_ready, 1e9)
        for _ in range(args.times if args.rate else 1):
            _print(f"requester: making request: {request!r}\n")
            future = client.call_async(request)
            cli.wait_until(future.done, 60.0)
            if not future.done():
                raise CliError(f"no response from {args.service_name}")
            _print(f"response:\n{future.result()!r}\n")
            if args.rate:
                cli.spin_for(1.0 / args.rate)
    return 0


# --- interface ---------------------------------------------------------------------------------
def _interface_file(name, kind_hint="msg"):
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    from .messages import InterfaceError, split_type

    parts = name.strip("/").split("/")
    kinds = [parts[1]] if len(parts) == 3 else ["msg", "srv", "action"]
    pkg, cls = parts[0], parts[-1]
    if len(parts) not in (2, 3):
        raise InterfaceError(f"Invalid name '{name}'. Expected pkg/msg/Name, pkg/srv/Name or pkg/action/Name")
    try:
        share = get_package_share_directory(pkg)
    except PackageNotFoundError:
        raise InterfaceError(f"Unknown package '{pkg}'") from None
    for kind in kinds:
        path = os.path.join(share, kind, f"{cls}.{kind}")
        if os.path.isfile(path):
            return path, pkg, kind
    split_type(name, kind_hint)
    raise InterfaceError(f"Could not find the interface '{name}'")


PRIMITIVES = {
    "bool",
    "byte",
    "char",
    "float32",
    "float64",
    "int8",
    "uint8",
    "int16",
    "uint16",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "string",
    "wstring",
}


def _expand(text, pkg, indent, no_comments, seen_depth=0):
    lines = []
    for line in text.splitlines():
        stripped = line.strip()
        if no_comments:
            line = line.split("#", 1)[0].rstrip()
            if not line:
                continue
        lines.append(indent + line)
        if not stripped or stripped.startswith("#") or stripped == "---":
            continue
        field_type = stripped.split()[0].split("[")[0].split("<")[0]
        if field_type in PRIMITIVES or "=" in stripped.split("#")[0] or seen_depth > 8:
            continue
        if "/" not in field_type:
            field_type = "std_msgs/Header" if field_type == "Header" else f"{pkg}/{field_type}"
        try:
            path, sub_pkg, _ = _interface_file(field_type.replace("/msg/", "/"), "msg")
        except ValueError:
            continue
        with open(path, encoding="utf-8") as f:
            lines += _expand(f.read(), sub_pkg, indent + "\t", no_comments, seen_depth + 1)
    return lines


INTERFACE_KINDS = (("msg", "Messages"), ("srv", "Services"), ("action", "Actions"))


def _interfaces(packages=None):
    """{kind: sorted 'pkg/kind/Name'} from the ament index (rosidl_interfaces resources)."""
    from ament_index_python import get_resource, get_resources

    found = {kind: [] for kind, _ in INTERFACE_KINDS}
    for pkg in sorted(packages or get_resources("rosidl_interfaces")):
        content, _path = get_resource("rosidl_interfaces", pkg)
        for line in content.splitlines():
            kind, _, file = line.strip().partition("/")
            stem, dot, ext = file.rpartition(".")
            if kind in found and dot and ext == kind:  # each interface has .idl and its source file
                found[kind].append(f"{pkg}/{kind}/{stem}")
    return {kind: sorted(set(names)) for kind, names in found.items()}


def interface_list(args):
    """ros2cli's layout: a heading per kind, each interface indented by four spaces."""
    only = [k for k, flag in (("msg", args.only_msgs), ("srv", args.only_srvs), ("action", args.only_actions)) if flag]
    found = _interfaces()
    for kind, title in INTERFACE_KINDS:
        if only and kind not in only:
            continue
        _print(f"{title}:")
        for name in found[kind]:
            _print(f"    {name}")
    return 0


def interface_packages(args):
    from ament_index_python import get_resources

    for pkg in sorted(get_resources("rosidl_interfaces")):
        _print(pkg)
    return 0


def interface_package(args):
    from ament_index_python import get_resources

    if args.package_name not in get_resources("rosidl_interfaces"):
        raise CliError(f"Unknown package '{args.package_name}'")
    for kind, _title in INTERFACE_KINDS:
        for name in _interfaces([args.package_name])[kind]:
            _print(name)
    return 0


def interface_show(args):
    from .messages import InterfaceError

    try:
        path, pkg, _kind = _interface_file(args.type)
    except InterfaceError as exc:
        raise CliError(str(exc)) from None
    with open(path, encoding="utf-8") as f:
        text = f.read()
    for line in _expand(text, pkg, "", args.no_comments):
        _print(line)
    return 0


# --- bag ----------------------------------------------------------------------------------------
def _size(n):
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024.0
    return f"{n:.1f} GiB"


def _when(ns):
    t = ns / 1e9
    return time.strftime("%b %d %Y %H:%M:%S", time.localtime(t)) + f".{int(ns % 1_000_000_000 / 1e6):03d} ({t:.9f})"


WRITER_NOT_DISTRO = "rosbags"  # what rosbags' writer puts in metadata's ros_distro


def _distro(reader):
    """The ROS distro the bag's metadata names; rosbags' writer names itself there instead,
    which says nothing about the distro, so such a bag reads 'unknown (written by rosbags)'."""
    distro = getattr(reader, "ros_distro", None)
    if not distro:
        return "unknown"
    if distro == WRITER_NOT_DISTRO:
        return "unknown (written by rosbags)"
    return distro


def bag_info(args):
    import pathlib
    from rosbags.rosbag2 import Reader

    path = pathlib.Path(args.bag_path)
    if not path.exists():
        raise CliError(f"[ERROR] [ros2bag]: bag {path}: no such file or folder")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        raise CliError(
            f"bag {path}: no metadata.yaml (not a bag, or a recording that was killed: "
            f"`ros2 run lbd_recorder recover` rebuilds it)"
        )
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises several types for damaged bags
        raise CliError(f"bag {path} can't be read: {exc}") from None
    try:
        files = sorted(p.name for p in (path.iterdir() if path.is_dir() else [path]) if p.suffix in (".mcap", ".db3"))
        size = sum((path / f).stat().st_size if path.is_dir() else path.stat().st_size for f in files)
        storage = "mcap" if any(f.endswith(".mcap") for f in files) else "sqlite3"
        conns = sorted(reader.connections, key=lambda c: c.topic)
        count = reader.message_count
        start, end = (reader.start_time, reader.end_time) if count else (0, 0)
        lines = [
            "",
            f"Files:             {files[0] if files else ''}",
            *[f"                   {f}" for f in files[1:]],
            f"Bag size:          {_size(size)}",
            f"Storage id:        {storage}",
            f"ROS Distro:        {_distro(reader)}",
            f"Duration:          {(end - start) / 1e9:.9f}s",
            f"Start:             {_when(start)}",
            f"End:               {_when(end)}",
            f"Messages:          {count}",
        ]
        topic_lines = [
            f"Topic: {c.topic} | Type: {c.msgtype} | Count: {c.msgcount} | Serialization Format: cdr" for c in conns
        ]
        if topic_lines:
            lines.append(f"Topic information: {topic_lines[0]}")
            lines += [f"                   {t}" for t in topic_lines[1:]]
        else:
            lines.append("Topic information: ")
        lines += ["Service:           0", "Service information: "]
    finally:
        reader.close()
    for line in lines:
        _print(line)
    return 0


def _run_node(pkg, exe, params: dict, extra=()):
    """exec `ros2 run pkg exe --ros-args -p ...` (signals then reach the node directly)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = get_package_prefix(pkg)
    except PackageNotFoundError:
        raise CliError(f"package '{pkg}' is not installed (is the workspace sourced?)") from None
    path = os.path.join(prefix, "lib", pkg, exe)
    if not os.access(path, os.X_OK):
        return None
    argv = [path, "--ros-args"]
    for k, v in params.items():
        argv += ["-p", f"{k}:={v}"]
    argv += list(extra)
    sys.stdout.flush()
    os.execv(path, argv)


def _yaml_list(items):
    return "[" + ",".join(f"'{t}'" for t in items) + "]"


def bag_record(args):
    params = {}
    if args.output:
        params["output"] = args.output
    else:
        params["output"] = time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
    if args.all:
        raise CliError(
            "ros2 bag record: -a/--all is not supported by lbd_recorder's recorder; name the topics "
            "(its default set is the demonstration topics: run it without topics)"
        )
    if args.topics:
        params["topics"] = _yaml_list(args.topics)
    if _run_node("lbd_recorder", "record", params) is None:
        raise CliError("the recorder (lbd_recorder record) is not installed")
    return 0


def bag_play(args):
    params = {"bag": args.bag_path, "rate": float(args.rate)}
    if args.loop:
        params["loop"] = "true"
    if args.topics:
        params["topics"] = _yaml_list(args.topics)
    if args.clock:
        params["clock"] = "true"
    if args.start_offset:
        params["start_offset_s"] = float(args.start_offset)
    if _run_node("lbd_recorder", "replay", params) is None:
        raise CliError(
            "ros2 bag play: the replay node (lbd_recorder replay) has not landed yet; "
            "read bags with lbd_recorder.bag_reader or `ros2 bag info` meanwhile"
        )
    return 0


# --- launch -------------------------------------------------------------------------------------
def launch(args):
    """`ros2 launch FILE.yaml [--only ...]` or `ros2 launch PKG FILE.yaml` (share/PKG/launch/FILE.yaml)."""
    from . import bringup

    rest = list(args.rest)
    target = args.package_or_file
    if target is None:
        raise CliError("usage: ros2 launch [PKG] FILE.yaml [--only LABEL,...] [--list]")
    if not os.path.exists(target) and rest and not rest[0].startswith("-"):
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            share = get_package_share_directory(target)
        except PackageNotFoundError:
            raise CliError(f"Package '{target}' not found") from None
        name = rest.pop(0)
        candidates = [os.path.join(share, "launch", name), os.path.join(share, name)]
        found = [c for c in candidates if os.path.isfile(c)]
        if not found:
            raise CliError(f"file '{name}' was not found in the share directory of package '{target}' [{share}]")
        target = found[0]
    if target.endswith((".py", ".xml")):
        raise CliError(
            f"{target}: launch files in Python or XML need the launch package, which is not "
            f"installable here; this ros2 launch starts bring-up YAML files (khepera_ros2cli README)"
        )
    return bringup.main([target, *rest])


# --- the parser -----------------------------------------------------------------------------------
def _positive_float(text):
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return value


def _strategy_args(parser):
    """ros2cli's discovery options (NodeStrategy): --spin-time waits exactly that long;
    there is no daemon here, so --no-daemon changes nothing, and the graph queries take no
    clock, so --use-sim-time changes nothing either."""
    parser.add_argument(
        "--spin-time",
        type=_positive_float,
        default=None,
        help="Spin time in seconds to wait for discovery (default: until the graph settles, 1-5 s)",
    )
    parser.add_argument("--no-daemon", action="store_true", help="Do not spawn nor use an already running daemon")
    parser.add_argument("-s", "--use-sim-time", action="store_true", help=argparse.SUPPRESS)


def _timeout_arg(parser):
    from .graph import DISCOVERY_MAX_S

    parser.add_argument(
        "--timeout",
        metavar="N",
        type=_positive_float,
        default=DISCOVERY_MAX_S,
        help="Wait for N seconds until node becomes available (default %(default)s sec)",
    )


QOS_PROFILES = [
    "unknown",
    "default",
    "system_default",
    "sensor_data",
    "services_default",
    "parameters",
    "parameter_events",
    "action_status_default",
    "best_available",
]


def _qos_args(parser, verb, default_profile):
    """ros2cli's --qos-* options (rclpy's short keys)."""
    parser.add_argument(
        "--qos-profile",
        choices=QOS_PROFILES,
        help=f"Quality of service preset profile to {verb} with (default: {default_profile})",
    )
    parser.add_argument(
        "--qos-depth",
        metavar="N",
        type=int,
        help=f"Queue size setting to {verb} with (overrides depth value of --qos-profile option)",
    )
    parser.add_argument("--qos-history", choices=["system_default", "keep_last", "keep_all", "unknown"])
    parser.add_argument(
        "--qos-reliability", choices=["system_default", "reliable", "best_effort", "unknown", "best_available"]
    )
    parser.add_argument(
        "--qos-durability", choices=["system_default", "transient_local", "volatile", "unknown", "best_available"]
    )


def _topic_parser(verbs):
    topic = verbs.add_parser("topic", help="topics").add_subparsers(dest="sub", metavar="COMMAND")
    t = topic.add_parser("list", help="Output a list of available topics")
    t.add_argument("-t", "--show-types", action="store_true")
    t.add_argument("-c", "--count-topics", action="store_true")
    _strategy_args(t)
    t.set_defaults(func=topic_list)
    t = topic.add_parser("info", help="Print information about a topic")
    t.add_argument("topic_name")
    t.add_argument("-v", "--verbose", action="store_true")
    _strategy_args(t)
    t.set_defaults(func=topic_info)
    t = topic.add_parser("type", help="Print a topic's type")
    t.add_argument("topic_name")
    _strategy_args(t)
    t.set_defaults(func=topic_type)
    t = topic.add_parser("find", help="Output a list of available topics of a given type")
    t.add_argument("topic_type")
    t.add_argument("-c", "--count-topics", action="store_true")
    t.add_argument("--include-hidden-topics", action="store_true")
    _strategy_args(t)
    t.set_defaults(func=topic_find)
    t = topic.add_parser("echo", help="Output messages from a topic")
    t.add_argument("topic_name")
    t.add_argument("message_type", nargs="?")
    t.add_argument("--once", action="store_true")
    t.add_argument(
        "--timeout",
        metavar="N",
        type=_positive_float,
        default=None,
        help="Set a timeout in seconds for waiting (then exit 0, with or without messages)",
    )
    t.add_argument("--field")
    t.add_argument("--full-length", "-f", action="store_true")
    t.add_argument("--truncate-length", "-l", type=int, default=128)
    t.add_argument("--no-arr", action="store_true")
    t.add_argument("--no-str", action="store_true")
    t.add_argument("--flow-style", action="store_true")
    _qos_args(t, "subscribe", "sensor_data")
    t.set_defaults(func=topic_echo)
    t = topic.add_parser("hz", help="Print the average publishing rate to screen")
    t.add_argument("topic_name")
    t.add_argument("--window", "-w", type=int, default=10000)
    t.set_defaults(func=topic_hz)
    t = topic.add_parser("bw", help="Display bandwidth used by topic")
    t.add_argument("topic")
    t.add_argument(
        "--window",
        "-w",
        type=int,
        default=BW_WINDOW,
        help="maximum window size, in # of messages, for calculating rate (default: %(default)s)",
    )
    t.set_defaults(func=topic_bw)
    t = topic.add_parser("pub", help="Publish a message to a topic")
    t.add_argument("topic_name")
    t.add_argument("message_type")
    t.add_argument("values", nargs="?", default="{}")
    t.add_argument("-r", "--rate", type=float, default=1.0)
    t.add_argument("-1", "--once", action="store_true")
    t.add_argument("-t", "--times", type=int, default=0)
    t.add_argument("-w", "--wait-matching-subscriptions", type=int, default=None)
    _qos_args(t, "publish", "default")
    t.set_defaults(func=topic_pub)


def _param_parser(verbs):
    param = verbs.add_parser("param", help="parameters").add_subparsers(dest="sub", metavar="COMMAND")
    q = param.add_parser("list", help="Output a list of available parameters")
    q.add_argument("node_name", nargs="?")
    q.add_argument("--param-prefixes", nargs="*", default=[])
    _strategy_args(q)
    _timeout_arg(q)
    q.set_defaults(func=param_list)
    q = param.add_parser("get", help="Get parameter")
    q.add_argument("node_name")
    q.add_argument("parameter_name")
    q.add_argument("--hide-type", action="store_true")
    _timeout_arg(q)
    q.set_defaults(func=param_get)
    q = param.add_parser("set", help="Set parameter")
    q.add_argument("node_name")
    q.add_argument("parameter_name")
    q.add_argument("value")
    _timeout_arg(q)
    q.set_defaults(func=param_set)
    q = param.add_parser("describe", help="Show descriptive information about declared parameters")
    q.add_argument("node_name")
    q.add_argument("parameter_names", nargs="+")
    _timeout_arg(q)
    q.set_defaults(func=param_describe)
    q = param.add_parser("dump", help="Show all of the parameters of a node in a YAML file format")
    q.add_argument("node_name")
    _timeout_arg(q)
    q.set_defaults(func=param_dump)
    q = param.add_parser("load", help="Load parameter file for a node")
    q.add_argument("node_name")
    q.add_argument("parameter_file")
    q.add_argument("--use-wildcard", action="store_true", help="Load parameters in the '/**' namespace into the node")
    _timeout_arg(q)
    q.set_defaults(func=param_load)


def _parser():
    p = argparse.ArgumentParser(prog="ros2", description="ros2 command line (rclpy stand-in for ros2cli)")
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    _topic_parser(verbs)

    node = verbs.add_parser("node", help="nodes").add_subparsers(dest="sub", metavar="COMMAND")
    n = node.add_parser("list", help="Output a list of available nodes")
    n.add_argument("-a", "--all", action="store_true")
    n.add_argument("-c", "--count-nodes", action="store_true")
    _strategy_args(n)
    n.set_defaults(func=node_list)
    n = node.add_parser("info", help="Output information about a node")
    n.add_argument("node_name")
    _strategy_args(n)
    n.set_defaults(func=node_info)

    _param_parser(verbs)

    service = verbs.add_parser("service", help="services").add_subparsers(dest="sub", metavar="COMMAND")
    s = service.add_parser("list", help="Output a list of available services")
    s.add_argument("-t", "--show-types", action="store_true")
    s.add_argument("-c", "--count-services", action="store_true")
    _strategy_args(s)
    s.set_defaults(func=service_list)
    s = service.add_parser("type", help="Output a service's type")
    s.add_argument("service_name")
    _strategy_args(s)
    s.set_defaults(func=service_type)
    s = service.add_parser("call", help="Call a service")
    s.add_argument("service_name")
    s.add_argument("service_type")
    s.add_argument("values", nargs="?", default="{}")
    s.add_argument("-r", "--rate", type=float, default=0.0)
    s.add_argument("--times", type=int, default=1, help=argparse.SUPPRESS)
    s.set_defaults(func=service_call)

    interface = verbs.add_parser("interface", help="interfaces").add_subparsers(dest="sub", metavar="COMMAND")
    i = interface.add_parser("show", help="Output the interface definition")
    i.add_argument("type")
    i.add_argument("--no-comments", action="store_true")
    i.set_defaults(func=interface_show)
    i = interface.add_parser("list", help="List all interface types available")
    i.add_argument("-m", "--only-msgs", action="store_true", help="Print out only the message types")
    i.add_argument("-s", "--only-srvs", action="store_true", help="Print out only the service types")
    i.add_argument("-a", "--only-actions", action="store_true", help="Print out only the action types")
    i.set_defaults(func=interface_list)
    i = interface.add_parser("packages", help="Output a list of packages that provide interfaces")
    i.set_defaults(func=interface_packages)
    i = interface.add_parser("package", help="Output a list of available interface types within one package")
    i.add_argument("package_name")
    i.set_defaults(func=interface_package)

    bag = verbs.add_parser("bag", help="bags (on lbd_recorder)").add_subparsers(dest="sub", metavar="COMMAND")
    b = bag.add_parser("info", help="Print information about a bag to the screen")
    b.add_argument("bag_path")
    b.set_defaults(func=bag_info)
    b = bag.add_parser("record", help="Record ROS data to a bag (lbd_recorder record)")
    b.add_argument("topics", nargs="*")
    b.add_argument("-o", "--output")
    b.add_argument("-a", "--all", action="store_true")
    b.set_defaults(func=bag_record)
    b = bag.add_parser("play", help="Play back ROS data from a bag (lbd_recorder replay)")
    b.add_argument("bag_path")
    b.add_argument("-r", "--rate", type=float, default=1.0)
    b.add_argument("-l", "--loop", action="store_true")
    b.add_argument("--topics", nargs="*", default=[])
    b.add_argument("--clock", nargs="?", const=40.0, type=float)
    b.add_argument("--start-offset", type=float, default=0.0)
    b.set_defaults(func=bag_play)

    la = verbs.add_parser("launch", help="start a bring-up YAML file (khepera_ros2cli bringup)")
    la.add_argument("package_or_file", nargs="?")
    la.add_argument("rest", nargs=argparse.REMAINDER)
    la.set_defaults(func=launch)
    return p


VERBS = ("topic", "node", "param", "service", "interface", "bag", "launch")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = _parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.parse_args(argv + ["--help"])
        return USAGE_EXIT
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from .messages import InterfaceError

    try:
        return args.func(args) or 0
    except (UsageError, InterfaceError) as exc:  # the user's input: a bad value, type or file
        print(str(exc), file=sys.stderr, flush=True)
        return USAGE_EXIT
    except CliError as exc:
        print(str(exc), file=sys.stderr, flush=True)
        return 1
    except KeyboardInterrupt:
        return 0
    except BrokenPipeError:  # `ros2 topic echo ... | head`
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except Exception as exc:
        if _ended_by_sigterm(exc):
            return SIGTERM_EXIT
        raise


def _ended_by_sigterm(exc) -> bool:
    """SIGTERM (e.g. `timeout`) shut rclpy's context down: a spin then ends with
    ExternalShutdownException, any other rclpy call with an RCLError (a RuntimeError).
    rclpy is only imported here if the verb used it (bag info and interface list don't)."""
    if "rclpy" not in sys.modules:
        return False
    from rclpy.executors import ExternalShutdownException
    from .graph import terminated

    return isinstance(exc, ExternalShutdownException) or (isinstance(exc, RuntimeError) and terminated())


if __name__ == "__main__":
    sys.exit(main())
