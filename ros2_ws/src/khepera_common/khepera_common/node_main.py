"""The one way every node of the project starts and stops (ros2/demos' talker on Jazzy):
spin in try, leave quietly on Ctrl-C or an external shutdown, always destroy the node and
shut rclpy down; a bad parameter becomes a one-line message and exit code 2."""
from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from .node_params import EXIT_BAD_PARAMETER, ParameterError


def run_node(factory: Callable[[], Node], label: str, args=None, on_exit: Callable[[Node], None] | None = None,
             config_errors=(ParameterError,)) -> int:
    """Construct the node with factory(), spin it, and clean up; returns the exit code.

    on_exit(node) runs before destroy_node (e.g. a recorder closing its bag). Exceptions
    of config_errors raised while constructing are reported as configuration errors."""
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        rclpy.spin(node)
    except config_errors as exc:
        print(f"{label}: {exc}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if on_exit is not None:
                on_exit(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def log_event(node: Node, level: str, text: str):
    """Log a core's (level, text) event at its severity: 'debug', 'info', 'warn', else error.
    One call site per severity, since rclpy refuses a second severity from one line."""
    log = node.get_logger()
    if level == "debug":
        log.debug(text)
    elif level == "info":
        log.info(text)
    elif level == "warn":
        log.warning(text)
    else:
        log.error(text)
