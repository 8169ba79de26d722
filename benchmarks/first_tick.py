"""
First-tick time of the controller on a fresh install (empty numba cache) and on a warm one.

    benchmarks/first_tick.py                      # config/unicycle.yaml, real time

Starts the installed ``sim`` and ``controller`` twice, first with an empty ``NUMBA_CACHE_DIR``
(what a fresh clone has before any run) and then with the cache that run left, and prints the
compute time of the first ticks (``~/compute_time``) and what the controller logged about its
kernels. Runs on a private domain (localhost only) of its own (held: no other run on the
machine shares it).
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


def first_ticks(config_path, cache_dir, work_dir, ticks=5):
    """Return (compute times of the first ``ticks`` ticks [s], the kernels log line)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64

    from gradnmpc_ros.processes import Child, executable
    from gradnmpc_ros.ros import OUTPUT_QOS

    seen = []
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = rclpy.create_node('first_tick', context=context)
    node.create_subscription(Float64, '/controller/compute_time',
                             lambda m: seen.append(m.data), OUTPUT_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    os.environ['NUMBA_CACHE_DIR'] = str(cache_dir)
    params = ['--ros-args', '--params-file', str(pathlib.Path(config_path).resolve())]
    children = [Child(name, [executable(name)] + params, work_dir)
                for name in ('sim', 'controller')]
    try:
        deadline = time.monotonic() + 120
        while len(seen) < ticks and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        for child in children:
            child.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    text = children[1].log_path.read_text(errors='replace')
    line = next((part.split(']: ', 1)[-1] for part in text.splitlines()
                 if 'kernels' in part or 'numpy path' in part), '?')
    return seen[:ticks], line


def main(argv=None):
    """Print the first ticks with an empty and with a warm numba cache."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--config', default='config/unicycle.yaml')
    args = parser.parse_args(argv)
    domain = private_domain()  # held (and printed) while the benchmark runs
    domain.apply()
    print(f'first_tick: on {domain.describe()}')
    print(f'| numba cache | first tick [ms] | ticks 2-5 [ms] | controller log ({args.config}) |')
    print('| --- | ---: | ---: | --- |')
    with tempfile.TemporaryDirectory(prefix='first-tick-') as work_dir:
        os.environ['ROS_LOG_DIR'] = work_dir
        cache = pathlib.Path(work_dir, 'numba-cache')
        for label in ('empty (fresh install)', 'warm (second run)'):
            times, line = first_ticks(args.config, cache, work_dir)
            rest = ', '.join(f'{1e3 * t:.2f}' for t in times[1:])
            first = f'{1e3 * times[0]:.2f}' if times else '-'
            print(f'| {label} | {first} | {rest} | {line} |')
    return 0


if __name__ == '__main__':
    sys.exit(machine.measured(main))
