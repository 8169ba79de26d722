"""
Measure the `sim` node: real-time loop accuracy and lockstep steps per second.

Run (after ``scripts/bootstrap``)::

    .venv/bin/python benchmarks/sim_rate.py                 # 5 s per case
    .venv/bin/python benchmarks/sim_rate.py --seconds 10 --ts 0.01 0.001

Real time: the installed ``sim`` runs with its timer at 1/ts; the table gives the period between
consecutive state stamps (node clock at each tick) and the delay from a stamp to its arrival at
a probe node in this process (same machine, DDS over localhost).

Lockstep: a probe answers every state with one command (an echo of a fixed input); the table
gives simulated steps per wall second. Runs on a private ROS domain of its own (held: no other
run on the machine shares it).
"""

import argparse
import contextlib
import io
import os
import pathlib
import sys
import time

import machine
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / 'test'))

import ros_harness  # noqa: E402


def _stats_ms(values_ns):
    """Return mean, std, min, p99, max of nanosecond values, in milliseconds."""
    arr = np.asarray(values_ns, dtype=float) * 1e-6
    return arr.mean(), arr.std(), arr.min(), np.percentile(arr, 99), arr.max()


def _domain():
    """Return the benchmark's private domain for a child (the harness's own is another)."""
    return {'ROS_DOMAIN_ID': os.environ['ROS_DOMAIN_ID']}


def real_time(probe, ts, seconds):
    """Run the sim in real time for ``seconds``; return (ticks, period stats, delay stats)."""
    from sensor_msgs.msg import JointState
    from gradnmpc_ros.ros.conversions import stamp_to_ns
    arrivals = []
    sub = probe.node.create_subscription(
        JointState, 'state', lambda m: arrivals.append((stamp_to_ns(m.header.stamp),
                                                        time.time_ns())), 100)
    try:
        with contextlib.redirect_stdout(io.StringIO()), ros_harness.NodeProcess(
                'sim', params={'model': 'unicycle', 'ts': ts}, env=_domain()) as sim:
            probe.wait_for(lambda: len(arrivals) >= 10, 30, 'first states', alive=[sim])
            start = len(arrivals)
            time.sleep(seconds)
            sample = arrivals[start:]
    finally:
        probe.node.destroy_subscription(sub)
    stamps = np.array([s for s, _ in sample], dtype=np.int64)
    delays = np.array([r - s for s, r in sample], dtype=np.int64)
    return len(sample), _stats_ms(np.diff(stamps)), _stats_ms(delays)


def lockstep(probe, seconds):
    """Run the sim in lockstep against an echo responder; return (steps, steps per second)."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from gradnmpc_ros.ros.conversions import stamp_to_ns
    pub = probe.node.create_publisher(Float64MultiArray, 'cmd', 10)
    answer = Float64MultiArray(data=[0.1, 0.05])
    seen = []

    def echo(msg):
        seen.append((stamp_to_ns(msg.header.stamp), time.monotonic()))
        pub.publish(answer)

    sub = probe.node.create_subscription(JointState, 'state', echo, 10)
    try:
        with contextlib.redirect_stdout(io.StringIO()), ros_harness.NodeProcess(
                'sim', params={'model': 'unicycle', 'lockstep': True,
                               'lockstep_timeout': 0.0}, env=_domain()) as sim:
            probe.wait_for(lambda: len(seen) >= 50, 30, 'lockstep steps', alive=[sim])
            k0, t0 = len(seen), time.monotonic()
            time.sleep(seconds)
            k1, t1 = len(seen), time.monotonic()
            warned = 'lockstep: no command' in sim.output()
    finally:
        probe.node.destroy_subscription(sub)
        probe.node.destroy_publisher(pub)
    return k1 - k0, (k1 - k0) / (t1 - t0), warned


def main(argv=None):
    """Print the real-time accuracy table and the lockstep rate."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='measuring time per case')
    parser.add_argument('--ts', type=float, nargs='+', default=[0.01], help='periods [s]')
    args = parser.parse_args(argv)
    ros_harness.apply_isolated_environ()
    from gradnmpc_ros.ros.isolation import private_domain
    domain = private_domain()  # held (and printed) while the benchmark runs
    domain.apply()
    print(f'sim_rate: on {domain.describe()}')
    import rclpy
    rclpy.init()
    probe = ros_harness.Probe('bench')
    try:
        print(f'real time, unicycle, {args.seconds:g} s per case; times in ms')
        print('| ts [s] | ticks | rate [Hz] | period mean | std | min | p99 | max '
              '| delay mean | p99 | max |')
        print('| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |')
        for ts in args.ts:
            n, per, delay = real_time(probe, ts, args.seconds)
            print(f'| {ts:g} | {n} | {n / args.seconds:.1f} | {per[0]:.3f} | {per[1]:.3f} | '
                  f'{per[2]:.3f} | {per[3]:.3f} | {per[4]:.3f} | {delay[0]:.3f} | '
                  f'{delay[3]:.3f} | {delay[4]:.3f} |')
        steps, rate, warned = lockstep(probe, args.seconds)
        print()
        print('lockstep, unicycle, echo responder in this process')
        print('| steps | steps/s | timeouts |')
        print('| --- | --- | --- |')
        print(f'| {steps} | {rate:.0f} | {"yes" if warned else "none"} |')
    finally:
        probe.destroy()
        ros_harness.stop_all()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(machine.measured(main))
