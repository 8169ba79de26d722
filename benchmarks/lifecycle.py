"""
Lifecycle transitions of a managed controller: how long each takes, first and later cycles.

    benchmarks/lifecycle.py                       # config/unicycle.yaml, 5 cycles
    benchmarks/lifecycle.py --config config/satellite.yaml --cycles 10

Starts the installed ``controller --managed`` and runs ``--cycles`` times configure, activate,
deactivate, cleanup through its ``change_state`` service (as ``ros2 lifecycle set`` does),
timing each call from request to answer (wall clock, this process; once its services are
up), and prints the first
cycle's times and the median and largest of the later ones. The first configure loads the
model and the numba kernels (from the disk cache ``scripts/bootstrap`` fills); a later one finds
them loaded. Runs on a private domain (localhost only) of its own.
"""

import argparse
import os
import pathlib
import statistics
import sys
import tempfile
import time

from gradnmpc_ros.ros.isolation import private_domain
import machine

TRANSITIONS = ('configure', 'activate', 'deactivate', 'cleanup')


def cycle_times(config_path, cycles, work_dir):
    """Return {transition: [seconds of each cycle]} of a managed controller."""
    import rclpy

    from gradnmpc_ros.processes import Child, executable
    from gradnmpc_ros.ros.lifecycle import request_transition

    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = rclpy.create_node('lifecycle_benchmark', context=context)
    params = ['--ros-args', '--params-file', str(pathlib.Path(config_path).resolve())]
    child = Child('controller', [executable('controller'), '--managed'] + params, work_dir)
    times = {label: [] for label in TRANSITIONS}
    try:
        from lifecycle_msgs.srv import GetState
        ready = node.create_client(GetState, '/controller/get_state')
        if not ready.wait_for_service(timeout_sec=120.0):  # the start is not timed
            raise RuntimeError(f'the controller did not come up: {child.tail()}')
        for _ in range(cycles):
            for label in TRANSITIONS:
                started = time.perf_counter()
                if not request_transition(node, '/controller', label, 120.0, child.alive):
                    raise RuntimeError(f'{label} failed: {child.tail()}')
                times[label].append(time.perf_counter() - started)
    finally:
        child.stop()
        node.destroy_node()
        rclpy.shutdown(context=context)
    return times


def main(argv=None):
    """Print the transition times of a managed controller."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--config', default='config/unicycle.yaml')
    parser.add_argument('--cycles', type=int, default=5)
    args = parser.parse_args(argv)
    if args.cycles < 2:
        parser.error(f'--cycles must be >= 2 (got {args.cycles})')
    domain = private_domain()  # held (and printed) while the benchmark runs
    domain.apply()
    print(f'lifecycle: on {domain.describe()}')
    with tempfile.TemporaryDirectory(prefix='lifecycle-') as work_dir:
        os.environ['ROS_LOG_DIR'] = work_dir
        times = cycle_times(args.config, args.cycles, work_dir)
    print(f'| transition ({args.config}) | first cycle [ms] | later: median [ms] | later: max '
          f'[ms] ({args.cycles - 1} cycles) |')
    print('| --- | ---: | ---: | ---: |')
    for label, seconds in times.items():
        later = seconds[1:]
        print(f'| {label} | {1e3 * seconds[0]:.1f} | {1e3 * statistics.median(later):.1f} | '
              f'{1e3 * max(later):.1f} |')
    return 0


if __name__ == '__main__':
    sys.exit(machine.measured(main))
