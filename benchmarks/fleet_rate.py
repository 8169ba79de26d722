"""
Real-time fleets: N robots (sim + controller each) at 1/ts, state rate, overruns, CPU and RSS.

    benchmarks/fleet_rate.py                               # N = 1, 5, 10, 15 in `fleet`, 15 s each
    benchmarks/fleet_rate.py --robots 10 --processes 1 2 --seconds 20
    benchmarks/fleet_rate.py --robots 1 --horizon 500 2000 --seconds 30
    benchmarks/fleet_rate.py --robots 1 5 --layout pairs   # one process per node, as before

Layouts: ``fleet`` runs the installed ``fleet`` executable (the robots' nodes share an
executor; ``--processes`` of them), ``pairs`` runs a ``sim`` and a ``controller`` process per
robot in its namespace. Each robot is the config's (default ``config/unicycle.yaml``) from its
x0; the run is measured for ``--seconds`` after every robot's first state and ``--warmup`` s.

Columns: the state rate of each robot (states received in the window / window; min-max over
the robots) and the largest gap between two states at this watcher; the controllers' overruns
(ticks longer than ts, from /diagnostics, counted inside the window) and mean / p99 tick time
(the whole tick, /diagnostics' last report); how many robots end within ``--tolerance`` of the
goal (and the largest final |x - x_d|); CPU of all the fleet's processes (100 % = one core) and
their RSS, in total and per robot. The watcher takes ``state`` undecoded, so that it costs the
fleet little.
"""

import argparse
import math
import os
import pathlib
import sys
import tempfile
import time

from gradnmpc_ros.ros.isolation import private_domain
import machine

REPO = pathlib.Path(__file__).resolve().parents[1]
CLOCK_TICKS = os.sysconf('SC_CLK_TCK')


def descendants(pid):
    """Return ``pid`` and every process below it (from /proc)."""
    children = {}
    for entry in pathlib.Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                parent = int((entry / 'stat').read_text().rsplit(')', 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(parent, []).append(int(entry.name))
    found, todo = [], [pid]
    while todo:
        current = todo.pop()
        found.append(current)
        todo.extend(children.get(current, []))
    return found


def cpu_seconds(pids):
    """Return the user + system CPU seconds of the processes (those gone count 0)."""
    total = 0.0
    for pid in pids:
        try:
            fields = pathlib.Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / CLOCK_TICKS
    return total


def rss_mb(pid):
    """Return the resident set size of a process [MB] (0 if gone)."""
    try:
        for line in pathlib.Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


class Watcher:
    """Follows every robot's ``state`` (undecoded) and the controllers' /diagnostics."""

    def __init__(self, namespaces):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import JointState

        from gradnmpc_ros.ros.spin import make_executor
        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=[])
        self.node = rclpy.create_node('fleet_watcher', context=self.context,
                                      start_parameter_services=False)
        self.arrivals = {ns: [] for ns in namespaces}
        self.last_raw = {}
        self.diagnostics = {}
        for ns in namespaces:
            self.node.create_subscription(JointState, f'{ns}/state', self._on_state(ns),
                                          QoSProfile(depth=100), raw=True)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                      100)
        self.executor = make_executor(context=self.context)
        self.executor.add_node(self.node)

    def _on_state(self, ns):
        arrivals = self.arrivals[ns]

        def take(raw):
            arrivals.append(time.monotonic())
            self.last_raw[ns] = raw
        return take

    def _on_diagnostics(self, msg):
        for status in msg.status:
            self.diagnostics[status.name.split(':')[0]] = (
                time.monotonic(), {kv.key: kv.value for kv in status.values})

    def spin_until(self, predicate, timeout, alive):
        """Spin until ``predicate()``; RuntimeError after ``timeout`` or if ``alive()`` fails."""
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise RuntimeError('timed out')
            problem = alive()
            if problem:
                raise RuntimeError(problem)
            self.executor.spin_once(timeout_sec=0.05)

    def last_state(self, ns):
        """Return the robot's last state vector (decoded now), or None."""
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState
        raw = self.last_raw.get(ns)
        return None if raw is None else list(deserialize_message(raw, JointState).position)

    def close(self):
        """Destroy the node and the context."""
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def _start(layout, robots, processes, config, overrides, work_dir):
    """Start the fleet; return (list of Child, namespaces)."""
    from gradnmpc_ros.processes import Child, executable
    ros = ['--ros-args', '--params-file', str(config)]
    for item in overrides:
        ros += ['-p', item]
    namespaces = [f'/robot{i}' for i in range(1, robots + 1)]
    if layout == 'fleet':
        return [Child('fleet', [executable('fleet'), '--robots', robots, '--processes',
                                processes] + ros, work_dir)], namespaces
    # the horizon is the controller's alone (a sim refuses it)
    sim_ros = [arg for arg, after in zip(ros, ros[1:] + [''])
               if not arg.startswith('horizon:=') and not after.startswith('horizon:=')]
    children, started = [], False
    try:
        for ns in namespaces:
            for exe, args in (('controller', ros), ('sim', sim_ros)):
                children.append(Child(f'{exe}{ns.replace("/", "_")}',
                                      [executable(exe)] + args + ['-r', f'__ns:={ns}'],
                                      work_dir))
        started = True
    finally:
        if not started:  # none is left running when a later one cannot start
            for child in children:
                child.stop()
    return children, namespaces


def measure(layout, robots, processes, config, overrides, seconds, warmup, tolerance,
            work_dir):
    """Run one fleet; return the row's values as a dict."""
    import numpy as np

    from gradnmpc_ros.experiment import Config
    goal = np.asarray(Config(config).goal, dtype=float)
    children, namespaces = _start(layout, robots, processes, config, overrides, work_dir)
    watcher = None
    try:
        watcher = Watcher(namespaces)

        def alive():
            dead = [c for c in children if not c.alive()]
            return dead and f'{dead[0].name} exited: {dead[0].tail()}'
        watcher.spin_until(lambda: all(watcher.arrivals.values()), 120, alive)
        settle = time.monotonic() + warmup
        watcher.spin_until(lambda: time.monotonic() > settle, warmup + 5, alive)
        pids = [pid for c in children for pid in descendants(c.process.pid)]
        start = time.monotonic()
        cpu0 = cpu_seconds(pids)
        first = {name: int(values.get('overruns', 0)) for name, (_, values)
                 in watcher.diagnostics.items()}
        end = start + seconds
        watcher.spin_until(lambda: time.monotonic() > end, seconds + 5, alive)
        cpu = (cpu_seconds(pids) - cpu0) / (time.monotonic() - start)
        rss = [rss_mb(pid) for pid in pids]
        # one more /diagnostics report from every controller, from after the window
        controllers = [f'{ns}/controller' for ns in namespaces]
        watcher.spin_until(lambda: all(watcher.diagnostics.get(c, (0,))[0] > end
                                       for c in controllers), 10, alive)
        rates, gaps = [], []
        for ns in namespaces:
            times = np.asarray([t for t in watcher.arrivals[ns] if start <= t < end])
            rates.append(len(times) / seconds)
            gaps.append(float(np.max(np.diff(times))) if len(times) > 1 else float('inf'))
        overruns, ticks, means, p99s = [], [], [], []
        for name in controllers:
            values = watcher.diagnostics[name][1]
            overruns.append(int(values['overruns']) - first.get(name, 0))
            ticks.append(int(values['ticks']))
            means.append(float(values.get(_key(values, 'mean compute time, last'), 'nan')))
            p99s.append(float(values.get(_key(values, 'p99 compute time, last'), 'nan')))
        errors = []
        for ns in namespaces:
            x = watcher.last_state(ns)
            errors.append(math.inf if x is None else float(np.linalg.norm(np.asarray(x) - goal)))
        converged = sum(error < tolerance for error in errors)
    finally:
        for child in children:
            child.stop()
        if watcher is not None:
            watcher.close()
    return {'rates': rates, 'gap': max(gaps), 'overruns': overruns, 'ticks': seconds * robots
            / float(Config(config).controller['ts']), 'mean': means, 'p99': p99s,
            'converged': converged, 'error': max(errors), 'cpu': 100.0 * cpu, 'rss': rss,
            'robots': robots}


def _key(values, prefix):
    """Return the key of ``values`` that starts with ``prefix`` (or the prefix)."""
    return next((key for key in values if key.startswith(prefix)), prefix)


def _span(values, fmt):
    """Format min-max of values (one value if they agree)."""
    low, high = fmt.format(min(values)), fmt.format(max(values))
    return low if low == high else f'{low}-{high}'


def main(argv=None):
    """Print the fleet table."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--robots', type=int, nargs='+', default=[1, 5, 10, 15])
    parser.add_argument('--processes', type=int, nargs='+', default=[2],
                        help='fleet processes (capped at the robots; default 2)')
    parser.add_argument('--layout', choices=('fleet', 'pairs'), default='fleet')
    parser.add_argument('--config', default=str(REPO / 'config' / 'unicycle.yaml'))
    parser.add_argument('--horizon', type=int, nargs='+', default=[None],
                        help="horizon M (default the config's)")
    parser.add_argument('-p', dest='overrides', action='append', default=[],
                        help='more parameter overrides NAME:=VALUE for every node')
    parser.add_argument('--seconds', type=float, default=15.0, help='window per row')
    parser.add_argument('--warmup', type=float, default=3.0, help='s before the window')
    parser.add_argument('--tolerance', type=float, default=1e-3, help='converged: |x - x_d|')
    args = parser.parse_args(argv)
    domain = private_domain()  # held (and printed) while the benchmark runs
    domain.apply()
    print(f'fleet_rate: on {domain.describe()}')
    print(f'real time, {pathlib.Path(args.config).name}, layout {args.layout}, '
          f'{args.seconds:g} s window after {args.warmup:g} s, {os.cpu_count()} CPUs, '
          f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}')
    print('| robots | M | processes | state rate [Hz] | largest gap [ms] | overruns '
          '| tick mean / p99 [ms] | converged (largest final error) | CPU [%] | CPU per robot [%] '
          '| RSS [MB] | RSS per robot [MB] | RSS per process [MB] |')
    print('| ---: | ---: | ---: | --- | ---: | --- | --- | ---: | ---: | ---: | ---: | ---: '
          '| --- |')
    failed = False
    with tempfile.TemporaryDirectory(prefix='fleet_rate-') as work_dir:
        for horizon in args.horizon:
            overrides = args.overrides + ([f'horizon:={horizon}'] if horizon else [])
            for robots in args.robots:
                for processes in (args.processes if args.layout == 'fleet' else [None]):
                    processes = min(processes, robots) if processes else 2 * robots
                    try:
                        row = measure(args.layout, robots, processes, args.config, overrides,
                                      args.seconds, args.warmup, args.tolerance, work_dir)
                    except (RuntimeError, KeyError, ValueError) as error:
                        print(f'| {robots} | {horizon or "-"} | {processes} | failed: {error}')
                        failed = True
                        continue
                    rss = sum(row['rss'])
                    print(f'| {robots} | {horizon or "cfg"} | {processes} '
                          f'| {_span(row["rates"], "{:.1f}")} | {1e3 * row["gap"]:.0f} '
                          f'| {sum(row["overruns"])} of {row["ticks"]:.0f} '
                          f'| {_span(row["mean"], "{:.2f}")} / {_span(row["p99"], "{:.2f}")} '
                          f'| {row["converged"]}/{robots} ({row["error"]:.1e}) | {row["cpu"]:.0f} '
                          f'| {row["cpu"] / robots:.1f} | {rss:.0f} | {rss / robots:.0f} '
                          f'| {_span([r for r in row["rss"] if r > 0], "{:.0f}")} |',
                          flush=True)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(machine.measured(main))
