"""
The replay node: publish the messages of an MCAP log again, with the recorded timing.

Run::

    ros2 run gradnmpc_ros replay runs/demo.mcap --rate 2 --topics /state /cmd --clock
    ros2 run gradnmpc_ros replay runs/demo.mcap --remap /state:=/old/state --loop
    ros2 run gradnmpc_ros replay runs/demo.mcap --what-if -o runs/h5.mcap --set horizon:=5

Payloads are published as recorded (serialized bytes, never re-encoded) by publishers of the
recorded type and QoS, spaced as recorded divided by ``--rate``; ``--clock`` also publishes
``/clock`` with each message's log time (the recorded ``/clock`` is then left out).

What-if mode starts the ``controller`` executable in namespace ``/whatif`` with the recorded
controller parameters (and the ``--set`` overrides), replays only the state stream (``state``,
``odom``, ``goal``, ``goal_pose``) into it, and writes a new log holding every original message
plus the new controller's topics under ``/whatif/`` (``/whatif/cmd``, ``/whatif/controller/...``)
on the original time line, so ``plot`` overlays the two. A what-if runs on a private ROS domain
of its own (printed first; :mod:`gradnmpc_ros.ros.isolation`): another run's states never reach
its controller, and the replayed states never reach another run's.

A missing, empty, non-MCAP, corrupt or truncated log ends with one error line and exit code 2
(``--allow-truncated`` replays the complete chunks of a log whose writer was killed).
"""


import argparse
from pathlib import Path
import signal
import sys
import threading
from typing import List, Optional

from gradnmpc_ros import processes
from gradnmpc_ros.logs.mcap_io import LogError, LogReader, LogTruncatedError, LogWriteError
from gradnmpc_ros.logs.replayer import (  # noqa: F401 - the replay API, importable from here
    DISCOVERY_TIMEOUT, parse_remaps, REPLAY_DEPTH, replay_qos, Replayer, ReplayError)
from gradnmpc_ros.logs.whatif import (  # noqa: F401 - the what-if API, importable from here
    run_whatif, WHATIF_NAMESPACE, whatif_parameters)
from gradnmpc_ros.ros import cli, isolation
from gradnmpc_ros.ros.spin import init_ros
import rclpy


def build_parser() -> argparse.ArgumentParser:
    """Return the command line of ``replay``."""
    parser = cli.help_parser(
        'replay', 'Publish the messages of a gradnmpc_ros MCAP log again, with the recorded '
        'timing (or feed its states to a what-if controller). ROS arguments (--ros-args -r '
        '__ns:=/robot1 ...) apply to the replaying node.',
        ['ros2 run gradnmpc_ros replay runs/unicycle.mcap --rate 2 --clock',
         'ros2 run gradnmpc_ros replay runs/unicycle.mcap --topics /state '
         '--remap /state:=/robot1/state',
         'ros2 run gradnmpc_ros replay runs/unicycle.mcap --what-if --set horizon:=20 '
         '-o runs/whatif.mcap',
         'ros2 run gradnmpc_ros plot runs/whatif.mcap -o figs/whatif   # original and what-if'])
    parser.add_argument('log', metavar='FILE.mcap', help='recorded run')
    parser.add_argument('--rate', type=float, default=1.0, help='speed factor (default 1)')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                        help='skip the first S seconds of the log')
    parser.add_argument('--loop', action='store_true', help='start over at the end')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', help='recorded topics to '
                        'publish (default: all)')
    parser.add_argument('--remap', nargs='+', default=[], metavar='FROM:=TO',
                        help='publish a recorded topic under another name')
    parser.add_argument('--clock', action='store_true',
                        help='publish /clock from the log time (use_sim_time for listeners)')
    parser.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='S',
                        help='wait up to S seconds until every topic has a subscriber '
                        '(default: wait only for the subscribers already running)')
    parser.add_argument('--allow-truncated', action='store_true',
                        help='replay the complete chunks of a log whose writer was killed')
    whatif = parser.add_argument_group('what-if mode')
    whatif.add_argument('--what-if', action='store_true',
                        help='feed the recorded states to a new controller (in /whatif) and '
                        'record its commands next to the originals')
    whatif.add_argument('-o', '--output', metavar='NEW.mcap',
                        help='log to write in what-if mode (must not exist; a missing '
                        'directory is created)')
    whatif.add_argument('--set', nargs='+', default=[], metavar='NAME:=VALUE',
                        help='controller parameters that differ from the recorded ones')
    whatif.add_argument('--controller-arg', nargs='+', default=[], metavar='ARG',
                        help='extra ROS arguments for the what-if controller')
    return parser


def main(args: Optional[List[str]] = None) -> int:
    """Run ``replay``; 0 when done, 2 with one error line for a bad log or bad options."""
    argv = list(sys.argv if args is None else args)
    parser = build_parser()
    ours, ros_args = cli.split_ros_args(argv[1:])
    options = parser.parse_args(ours)
    if not options.rate > 0:
        parser.error(f'--rate must be > 0, got {options.rate}')
    if not options.start_offset >= 0:
        parser.error(f'--start-offset must be >= 0, got {options.start_offset}')
    if options.what_if and not options.output:
        parser.error('--what-if needs --output NEW.mcap')
    try:
        remaps = parse_remaps(options.remap)
        log = LogReader(options.log, allow_truncated=options.allow_truncated)
        if options.what_if and Path(options.output).exists():
            raise LogWriteError(options.output, 'exists already (choose another --output)')
        if options.what_if:
            whatif_parameters(log, options.set)  # refuse bad --set before anything starts
    except (LogError, ReplayError, LogWriteError) as exc:
        hint = ' (--allow-truncated replays its complete chunks)' \
            if isinstance(exc, LogTruncatedError) else ''
        print(f'replay: error: {exc}{hint}', file=sys.stderr)
        return 2
    if log.truncated:
        print(f'replay: warning: {log.path}: {log.problem}', file=sys.stderr)
    stop = threading.Event()
    signals = processes.SignalFlag(stop).install()
    private = None
    if options.what_if:
        # The replayed states and the what-if controller on a domain of their own: nothing of
        # another run reaches them, and they reach nobody else's controller.
        try:
            private = isolation.private_domain()
        except isolation.NoFreeDomain as exc:
            print(f'replay: error: {exc}', file=sys.stderr)
            return 2
        private.apply()
        print(f'replay: what-if on {private.describe()}', flush=True)
    try:
        init_ros(argv[:1] + ros_args, 'replay')
    except cli.StartupError as exc:
        print(f'replay: error: {exc}', file=sys.stderr)
        return cli.EXIT_BAD_ARGUMENTS
    try:
        if options.what_if:
            return run_whatif(log, Path(options.output), options, stop, signals)
        node = Replayer(log, options.topics, remaps, options.clock)
        try:
            if options.wait_for_subscribers > 0:
                node.wait_for_subscribers(options.wait_for_subscribers, stop)
            elif not node.wait_for_running_subscribers(stop):
                node.get_logger().warning('not every running subscriber matched within '
                                          f'{DISCOVERY_TIMEOUT:g} s; replaying anyway')
            count = node.play(stop, options.rate, options.start_offset, options.loop)
            node.wait_for_delivery(0.5 if stop.is_set() else 2.0)
            print(f'replay: published {count} messages from {log.path}')
        finally:
            node.destroy_node()
        if signals.signum is not None and not options.loop:  # --loop ends only this way
            print(f'replay: interrupted ({signal.Signals(signals.signum).name}) after {count} '
                  f'of {len(node.messages)} messages', file=sys.stderr)
            return signals.exit_code
        return 0
    except (ReplayError, LogError, LogWriteError) as exc:
        print(f'replay: error: {exc}', file=sys.stderr)
        return 2
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
