"""Process environment every entry point of the project sets before it touches DDS."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any


def default_localhost_discovery() -> None:
    """DDS discovery on loopback unless the user chose otherwise: a user who sets
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` for a multi-host graph keeps it."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def params_files(argv: list[str]) -> list[str]:
    """The ``--params-file`` paths of a command line's ``--ros-args`` part, in order."""
    files, in_ros_args = [], False
    for i, arg in enumerate(argv):
        if arg == "--ros-args":
            in_ros_args = True
        elif arg == "--":
            in_ros_args = False
        elif in_ros_args and arg == "--params-file" and i + 1 < len(argv):
            files.append(argv[i + 1])
    return files


def exit_on_bad_params_files(args: list[str] | None, program: str) -> None:
    """Check every params file a node was started with against the schema before rclpy reads it: rcl ignores
    an entry no node declares, so a misspelt key (``scene.target_rcs_m``) would run with the default. A bad
    file ends the process with exit code 2 and one line naming the file, the key and the value."""
    import sys

    from haps_model.params import ParameterError, normalise_node_keys, read_yaml
    from haps_model.schema import validate_document

    for path in params_files(list(sys.argv if args is None else args)):
        try:
            validate_document(normalise_node_keys(read_yaml(path)))
        except ParameterError as exc:
            print(f"{program}: {path}: {exc}", file=sys.stderr)
            raise SystemExit(2) from None


def run_node(
    args: list[str] | None,
    program: str,
    make_node: Callable[[], Any],
    *,
    spin: Callable[[Any], None] | None = None,
    at_exit: Callable[[Any], None] | None = None,
) -> None:
    """The ``main()`` of a console-entry node (the ros2/demos pattern): loopback discovery by default, the
    params files checked (exit 2 on a bad one), ``spin(node)`` (default ``rclpy.spin``) until it returns or
    Ctrl-C / SIGTERM (both end it cleanly, exit 0), then ``at_exit(node)`` (e.g. the ledger's log line) and
    the node destroyed, also after an error."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    default_localhost_discovery()
    exit_on_bad_params_files(args, program)
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        (spin or rclpy.spin)(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # Ctrl-C / SIGTERM shuts the context down from the signal handler; if that lands between the
        # executor's ok() check and its next wait set, rclpy raises RCLError ("the given context is not
        # valid") instead of ExternalShutdownException. Only that case is a clean end: a live context re-raises.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            if at_exit is not None:
                at_exit(node)
            node.destroy_node()
        rclpy.try_shutdown()
