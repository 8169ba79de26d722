"""
Lockstep loop rate of sim + controller: simulated steps per wall second, one row per config.

    benchmarks/loop_rate.py                       # every config/*.yaml, 1000 steps each
    benchmarks/loop_rate.py config/unicycle.yaml --steps 3000
    benchmarks/loop_rate.py --timer-on-sim-time      # the controller on its timer, use_sim_time

Runs the installed ``sim`` (lockstep) and ``controller`` (tick_on_state) as separate processes,
over DDS on a private domain (localhost only) unless ROS_DOMAIN_ID is set, and times the state
stream between step ``--skip`` and step ``--skip + --steps`` (so start-up is not counted).
"""

import argparse
import os
import pathlib
import random
import sys
import tempfile
import threading
import time


def measure(config_path, steps, skip, work_dir, tick=('-p', 'tick_on_state:=true')):
    """Return (steps per second, controller mean tick compute time [ms] or None)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from gradnmpc_ros.experiment import Child, Config, executable

    config = Config(config_path)
    ts = config.controller['ts']
    marks = {}
    compute = []

    def on_state(msg):
        k = int(round((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec) / ts))
        for mark in (skip, skip + steps):
            if k >= mark and mark not in marks:
                marks[mark] = (time.perf_counter(), k)  # first state seen at or after mark

    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = rclpy.create_node('loop_rate', context=context)
    node.create_subscription(JointState, 'state', on_state, QoSProfile(depth=1000))
    node.create_subscription(Float64, '/controller/compute_time',
                             lambda m: compute.append(m.data), QoSProfile(depth=1000))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    params = ['--ros-args', '--params-file', str(pathlib.Path(config_path).resolve())]
    children = []
    try:
        children.append(Child('sim', [executable('sim')] + params + ['-p', 'lockstep:=true'],
                              work_dir))
        deadline = time.monotonic() + 30
        while node.count_publishers('state') == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # the watcher's own match with the simulator
        children.append(Child('controller', [executable('controller')] + params
                              + list(tick), work_dir))
        deadline = time.monotonic() + 120
        while skip + steps not in marks and time.monotonic() < deadline:
            if not all(c.alive() for c in children):
                raise RuntimeError(' / '.join(c.tail() for c in children))
            time.sleep(0.01)
        if skip + steps not in marks or skip not in marks:
            raise RuntimeError(f'{config_path}: did not reach step {skip + steps}')
    finally:
        for child in reversed(children):
            child.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    (start, k_start), (end, k_end) = marks[skip], marks[skip + steps]
    rate = (k_end - k_start) / (end - start)
    mean_ms = 1e3 * sum(compute) / len(compute) if compute else None
    return rate, mean_ms


def main(argv=None):
    """Print the loop-rate table."""
    repo = pathlib.Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('configs', nargs='*', help='params files (default: config/*.yaml)')
    parser.add_argument('--steps', type=int, default=1000, help='steps timed per config')
    parser.add_argument('--skip', type=int, default=100, help='steps skipped at the start')
    parser.add_argument('--timer-on-sim-time', action='store_true',
                        help='run the controller on its timer with use_sim_time (not '
                        'tick_on_state)')
    args = parser.parse_args(argv)
    tick = (('-p', 'use_sim_time:=true') if args.timer_on_sim_time else
            ('-p', 'tick_on_state:=true'))
    configs = args.configs or sorted(str(p) for p in (repo / 'config').glob('*.yaml'))
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(100, 200)))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    print(f'lockstep sim + controller ({" ".join(tick[1:])}), {args.steps} steps after '
          f'{args.skip}, '
          f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, {os.cpu_count()} CPUs')
    print(f'| {"config":26s} | {"M":>4s} | {"steps/s":>8s} | {"ms/step":>8s} | '
          f'{"ctrl ms/tick":>12s} |')
    print(f'| {"-" * 26} | {"-" * 4} | {"-" * 8} | {"-" * 8} | {"-" * 12} |')
    from gradnmpc_ros.experiment import Config
    failed = False
    with tempfile.TemporaryDirectory(prefix='loop_rate-') as work_dir:
        for path in configs:
            name = pathlib.Path(path).stem
            try:
                rate, compute = measure(path, args.steps, args.skip, work_dir, tick)
            except (RuntimeError, ValueError, FileNotFoundError) as error:
                print(f'| {name:26s} | failed: {error}')
                failed = True
                continue
            horizon = Config(path).controller['horizon']
            ctrl = '-' if compute is None else f'{compute:.3f}'
            print(f'| {name:26s} | {horizon:4d} | {rate:8.0f} | {1e3 / rate:8.3f} | '
                  f'{ctrl:>12s} |', flush=True)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
