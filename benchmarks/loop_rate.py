"""
Lockstep loop rate of sim + controller: simulated steps per wall second, one row per config.

    benchmarks/loop_rate.py                       # every config/*.yaml, 1000 steps each
    benchmarks/loop_rate.py config/unicycle.yaml --steps 3000
    benchmarks/loop_rate.py --timer-on-sim-time      # the controller on its timer, use_sim_time
    benchmarks/loop_rate.py config/unicycle.yaml --fleet   # both nodes in one `fleet` process

Runs the installed ``sim`` (lockstep) and ``controller`` (tick_on_state) as separate processes,
over DDS on a private domain (localhost only) of its own (held: no other run on the machine
shares it), and times the run from the controller's first /diagnostics report after tick
``--skip`` to its first report ``--steps`` ticks later (so start-up is not counted): the rate
is the ticks counted between them over the wall time between their arrivals (reports come
about once a second, so the window is at least ``--steps`` ticks). The watcher reads nothing
else, so it is no third reader of the loop's messages and no third busy process on the
cores; ``--watch-state`` times the state stream instead, undecoded, as a watcher of the run
(``experiment``) does, which costs the loop a delivery per step and the watcher's CPU. The
mean tick time (the whole tick) is the controller's, from the same reports.
"CPU ms/step" is the CPU time of the nodes' processes (all threads) per step; its inverse is
the rate the loop would reach if nothing else ran and the nodes never waited for each other's
wake-up, which on a shared machine says more than the measured rate.
"""

import argparse
import os
import pathlib
import struct
import sys
import tempfile
import time

from fleet_rate import cpu_seconds, descendants
from gradnmpc_ros.ros.isolation import private_domain
import machine
import yaml


def measure(config_path, steps, skip, work_dir, tick=('-p', 'tick_on_state:=true'),
            fleet=False, watch_state=False):
    """Return (steps per second, mean tick time [ms] or None, CPU [ms] per step of the nodes)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    from gradnmpc_ros.experiment import Config
    from gradnmpc_ros.processes import Child, executable
    from gradnmpc_ros.ros.spin import make_executor

    namespace = '/robot1' if fleet else ''
    config = Config(config_path)
    ts_ns = int(round(config.controller['ts'] * 1e9))
    marks = {}
    compute = []

    def mark(k):
        # the first step seen at or after each mark, and the CPU the nodes used until then
        if 'start' not in marks and k >= skip:
            marks['start'] = (time.perf_counter(), k, cpu_seconds(pids))
        elif 'start' in marks and 'end' not in marks and k >= marks['start'][1] + steps:
            marks['end'] = (time.perf_counter(), k, cpu_seconds(pids))

    def on_state(raw):
        # undecoded (cheap): the stamp is the first field after the 4-byte CDR header
        sec, nanosec = struct.unpack_from('<iI', raw, 4)
        mark(int(round((sec * 1_000_000_000 + nanosec) / ts_ns)))

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name.startswith(f'{namespace}/controller:'):
                values = {kv.key: kv.value for kv in status.values}
                compute[:] = [value for key, value in values.items()
                              if key.startswith('mean compute time, last')]
                if not watch_state and values.get('ticks', 'n/a') != 'n/a':
                    mark(int(values['ticks']))

    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = rclpy.create_node('loop_rate', context=context)
    if watch_state:
        node.create_subscription(JointState, f'{namespace}/state', on_state,
                                 QoSProfile(depth=1000), raw=True)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    # The watcher spins in this thread (an EventsExecutor does not spin in another one).
    executor = make_executor(context=context)
    executor.add_node(node)

    def wait(predicate, timeout):
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            if not all(c.alive() for c in children):
                raise RuntimeError(' / '.join(c.tail() for c in children))
            executor.spin_once(timeout_sec=0.01)
        return predicate()

    params = ['--ros-args', '--params-file', str(pathlib.Path(config_path).resolve())]
    children, pids = [], []
    try:
        if fleet:
            # One process starts both nodes: a watcher of the state must be matched before the
            # run starts, or a fast run would be past the marks before it.
            data = yaml.safe_load(pathlib.Path(config_path).read_text())
            for key, section in data.items():
                if key.endswith('sim'):
                    section['ros__parameters']['wait_for_readers'] = 1 + watch_state
            waiting = pathlib.Path(work_dir) / f'fleet-{pathlib.Path(config_path).name}'
            waiting.write_text(yaml.safe_dump(data, sort_keys=False))
            params = ['--ros-args', '--params-file', str(waiting)]
            children.append(Child('fleet', [executable('fleet'), '--robots', '1'] + params
                                  + ['-p', 'lockstep:=true'] + list(tick), work_dir))
        else:
            children.append(Child('sim', [executable('sim')] + params
                                  + ['-p', 'lockstep:=true'], work_dir))
            wait(lambda: node.count_publishers('state') > 0, 30)
            if watch_state:
                matched = time.monotonic() + 1.0  # the watcher's own match with the simulator
                wait(lambda: time.monotonic() > matched, 2.0)
            children.append(Child('controller', [executable('controller')] + params
                                  + list(tick), work_dir))
        pids = [pid for child in children for pid in descendants(child.process.pid)]
        if not wait(lambda: 'end' in marks, 120):
            raise RuntimeError(f'{config_path}: did not reach step {skip + steps}')
        wait(lambda: compute, 3.0)  # a /diagnostics report for the tick time (about 1 Hz)
    finally:
        for child in reversed(children):
            child.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    (start, k_start, cpu_start), (end, k_end, cpu_end) = marks['start'], marks['end']
    rate = (k_end - k_start) / (end - start)
    mean_ms = float(compute[0]) if compute else None
    return rate, mean_ms, 1e3 * (cpu_end - cpu_start) / (k_end - k_start)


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
    parser.add_argument('--fleet', action='store_true',
                        help='sim and controller in one `fleet --robots 1` process (still '
                        'over DDS, without the hop between processes)')
    parser.add_argument('--watch-state', action='store_true',
                        help='time the state stream (a third reader of it, as the watcher of '
                        '`experiment` is) instead of the tick count the controller reports '
                        'on /diagnostics')
    args = parser.parse_args(argv)
    tick = (('-p', 'use_sim_time:=true') if args.timer_on_sim_time else
            ('-p', 'tick_on_state:=true'))
    configs = args.configs or sorted(str(p) for p in (repo / 'config').glob('*.yaml'))
    domain = private_domain()  # held (and printed) while the benchmark runs
    domain.apply()
    print(f'loop_rate: on {domain.describe()}')
    layout = 'one fleet process' if args.fleet else 'two processes'
    timed = 'the state stream' if args.watch_state else 'ticks on /diagnostics'
    print(f'lockstep sim + controller ({" ".join(tick[1:])}, {layout}), {args.steps} steps after '
          f'{args.skip}, timed by {timed}, '
          f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, {os.cpu_count()} CPUs')
    print(f'| {"config":26s} | {"M":>4s} | {"steps/s":>8s} | {"ms/step":>8s} | '
          f'{"ctrl ms/tick":>12s} | {"CPU ms/step":>11s} | {"CPU bound steps/s":>17s} |')
    print(f'| {"-" * 26} | {"-" * 4} | {"-" * 8} | {"-" * 8} | {"-" * 12} | {"-" * 11} '
          f'| {"-" * 17} |')
    from gradnmpc_ros.experiment import Config
    failed = False
    with tempfile.TemporaryDirectory(prefix='loop_rate-') as work_dir:
        for path in configs:
            name = pathlib.Path(path).stem
            try:
                rate, compute, cpu = measure(path, args.steps, args.skip, work_dir, tick,
                                             args.fleet, args.watch_state)
            except (RuntimeError, ValueError, FileNotFoundError) as error:
                print(f'| {name:26s} | failed: {error}')
                failed = True
                continue
            horizon = Config(path).controller['horizon']
            ctrl = '-' if compute is None else f'{compute:.3f}'
            print(f'| {name:26s} | {horizon:4d} | {rate:8.0f} | {1e3 / rate:8.3f} | '
                  f'{ctrl:>12s} | {cpu:11.3f} | {1e3 / cpu:17.0f} |', flush=True)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(machine.measured(main))
