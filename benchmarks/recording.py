"""
What a recorder keeps of a run, by when it was started: fraction of states, commands, outputs.

    benchmarks/recording.py                          # config/unicycle.yaml, real time
    benchmarks/recording.py --offsets -2 0 5 --run-time 10

For each offset the installed ``sim`` and ``controller`` start with the config's (default) node
parameters, and ``record`` starts ``offset`` seconds after them (negative: before them). A
reference reader in this process subscribes (transient local, before anything starts) to
``state``, ``cmd`` and the controller's per-tick outputs; after ``--run-time`` seconds the nodes
stop, then the recorder. Each row compares the log with the reference: the fraction of each
stream kept and whether the log starts at the run's first state (x0) and first tick.
A last row replays the first log (no option) to a reader that runs before ``replay`` starts
and counts what arrives. Runs on a private domain (localhost
only) of its own (held: no other run on the machine shares it).
"""

import argparse
import os
import pathlib
import sys
import tempfile
import threading
import time

from gradnmpc_ros.ros.isolation import private_domain
import machine

PER_TICK = ('predicted_error', 'state_error', 'step_size', 'compute_time')


def measure(config_path, offset, run_time, work_dir):
    """Return a dict of the fractions kept and the first-state checks for one offset."""
    import numpy as np
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray

    from gradnmpc_ros.experiment import Config
    from gradnmpc_ros.processes import Child, executable
    from gradnmpc_ros.logs.mcap_io import LogReader
    from gradnmpc_ros.ros import COMMAND_QOS, OUTPUT_QOS

    config = Config(config_path)
    x0 = np.asarray(config.sim['x0'], dtype=float)
    topics = {'/state': JointState, '/cmd': Float64MultiArray}
    topics.update({f'/controller/{name}': Float64 for name in PER_TICK})
    seen = {topic: [] for topic in topics}
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = rclpy.create_node('recording_reference', context=context)
    for topic, kind in topics.items():
        qos = COMMAND_QOS if topic == '/cmd' else OUTPUT_QOS
        node.create_subscription(kind, topic, lambda m, t=topic: seen[t].append(m), qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    path = pathlib.Path(work_dir, f'offset{offset:+g}.mcap')
    params = ['--ros-args', '--params-file', str(pathlib.Path(config_path).resolve())]
    nodes, recorder = [], None

    def start_recorder():
        return Child(f'record{offset:+g}', [executable('record'), '-o', path], work_dir)

    try:
        if offset <= 0:
            recorder = start_recorder()
            time.sleep(-offset)
        nodes.append(Child('sim', [executable('sim')] + params, work_dir))
        nodes.append(Child('controller', [executable('controller')] + params, work_dir))
        started = time.monotonic()
        if offset > 0:
            time.sleep(offset)
            recorder = start_recorder()
        time.sleep(max(0.0, started + run_time - time.monotonic()))
    finally:
        for child in nodes:
            child.stop()
        time.sleep(1.0)  # what is in flight reaches both readers
        if recorder is not None:
            recorder.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    log = LogReader(path)
    kept = {topic: 0 for topic in topics}
    first = {}
    for message in log.messages(topics):
        kept[message.topic] += 1
        first.setdefault(message.topic, message.msg)
    row = {topic: kept[topic] / max(1, len(seen[topic])) for topic in topics}
    row['reference'] = len(seen['/state'])
    row['first state = x0'] = '/state' in first and np.allclose(first['/state'].position, x0)
    row['first tick'] = ('/controller/state_error' in first and bool(
        seen['/controller/state_error']) and first['/controller/state_error'].data ==
        seen['/controller/state_error'][0].data)
    row['path'] = path
    return row


def measure_replay(path, work_dir):
    """Replay ``path`` to readers that run first; return (fraction of states, of commands)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from gradnmpc_ros.processes import Child, executable
    from gradnmpc_ros.logs.mcap_io import LogReader

    log = LogReader(path)
    recorded = {t: log.channels[t].message_count for t in ('/state', '/cmd')}
    got = {'/state': 0, '/cmd': 0}
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = rclpy.create_node('replay_reference', context=context)
    for topic, kind in (('/state', JointState), ('/cmd', Float64MultiArray)):
        node.create_subscription(kind, topic, lambda _m, t=topic: got.__setitem__(
            t, got[t] + 1), 1000)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        time.sleep(4.0)  # the readers run before the replay starts
        child = Child('replay', [executable('replay'), path, '--topics', '/state', '/cmd'],
                      work_dir)
        child.process.wait(300)
        time.sleep(1.0)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    return got['/state'] / recorded['/state'], got['/cmd'] / recorded['/cmd']


def main(argv=None):
    """Print one row per recorder offset."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--config', default='config/unicycle.yaml')
    parser.add_argument('--offsets', type=float, nargs='+', default=[-2.0, 0.0, 5.0],
                        help='recorder start minus node start [s] (default -2 0 5)')
    parser.add_argument('--run-time', type=float, default=10.0,
                        help='seconds the nodes run (default 10)')
    args = parser.parse_args(argv)
    domain = private_domain()  # held (and printed) while the benchmark runs
    domain.apply()
    print(f'recording: on {domain.describe()}')
    print(f'{args.config}, real time, {args.run_time:g} s runs\n')  # (a table row has no tail)
    print('| recorder start | states | commands | per-tick outputs (min) | reference states '
          '| first state = x0 | first tick kept |')
    print('| ---: | ---: | ---: | ---: | ---: | --- | --- |')
    replayed = None
    for offset in args.offsets:
        with tempfile.TemporaryDirectory(prefix='recording-') as work_dir:
            os.environ['ROS_LOG_DIR'] = work_dir
            row = measure(args.config, offset, args.run_time, work_dir)
            if replayed is None:
                replayed = measure_replay(row['path'], work_dir)
        when = 'with the nodes' if offset == 0 else (
            f'{-offset:g} s before' if offset < 0 else f'{offset:g} s after')
        outputs = min(row[f'/controller/{name}'] for name in PER_TICK)
        print(f'| {when} | {row["/state"]:.1%} | {row["/cmd"]:.1%} | {outputs:.1%} | '
              f'{row["reference"]} | {"yes" if row["first state = x0"] else "NO"} | '
              f'{"yes" if row["first tick"] else "NO"} |')
    if replayed is not None:
        print(f'\nreplay (no option) to readers running 4 s before it: {replayed[0]:.1%} of '
              f'/state, {replayed[1]:.1%} of /cmd arrived')
    return 0


if __name__ == '__main__':
    sys.exit(machine.measured(main))
