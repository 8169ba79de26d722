"""
What the experiment's watcher sees of a run: states by simulated time, the controller's reports.

:class:`Watch` holds what was seen and applies the stop rule (no ROS); :func:`watcher` makes the
rclpy node that feeds it, and :func:`foreign_publishers` tells whether the run's topics have a
publisher that is not the run's.
"""

import math
import time

from gradnmpc_ros.core.tracks import tracking_error
import numpy as np

WATCH_DEPTH = 10000  # states the watcher's reader holds between two drains


class Watch:
    """What the watcher saw: state errors by simulated time, commands, compute times."""

    def __init__(self, goal, ts, tolerance, settle_time, max_time=math.inf):
        self.goal = np.asarray(goal, dtype=float)
        self.ts = float(ts)
        self.tolerance = float(tolerance)
        self.settle_time = float(settle_time)
        self.max_time = float(max_time)
        self.restart()
        self.last_state_wall = None
        self.last_stamp_ns = None  # the stamp of the last state seen, as sent [ns]
        self.stored_stamp_ns = -1  # the last state's stamp the recorder has stored [ns]
        self.diagnostics = {}
        self.foreign = None  # why a state seen is not the run's (another model's)
        self.tracked = None  # (model, reference, counted from [s]) of a tracking run
        self.not_before = -math.inf  # the stop rule waits for this time [s] (a reference's end)

    def follow(self, model, reference, counted_from):
        """
        Measure the tracking error of each state against ``reference`` (its time 0: state 0).

        The stop rule then waits for the reference's end plus ``settle_time``; the error counts
        from ``counted_from`` [s] (:func:`~gradnmpc_ros.core.tracks.first_lap_end`).
        """
        self.tracked = (model, reference, float(counted_from))
        self.not_before = reference.end_time + self.settle_time

    def restart(self):
        """Start the run afresh: the next state is tick 0."""
        self.t0 = None
        self.time = None
        self.error = math.nan
        self.states = 0
        self.below_since = None
        self.times = []
        self.errors = []
        self.tracking_errors = []

    def on_state(self, stamp_s, x):
        """
        Record a state stamped ``stamp_s`` [s]; times count from the run's first state.

        States after ``max_time`` are not taken: the verdict is the one at the limit, however
        late the caller looks (a lockstep run outpaces a polling loop). A state stamped as the
        last one taken is the same state offered again (the lockstep simulator re-publishes
        state 0 until the first command arrives): not another tick.
        """
        if self.time is not None and self.time >= self.max_time:
            return
        if self.t0 is None:
            self.t0 = stamp_s
        stamp_s -= self.t0
        if self.times and stamp_s == self.times[-1]:
            self.last_state_wall = time.monotonic()
            return
        self.states += 1
        self.last_state_wall = time.monotonic()
        self.time = stamp_s
        self.error = float(np.linalg.norm(np.asarray(x, dtype=float) - self.goal))
        self.times.append(stamp_s)
        self.errors.append(self.error)
        if self.tracked is not None:
            model, reference, _ = self.tracked
            self.tracking_errors.append(float(tracking_error(model, x, reference.state(stamp_s))))
        if self.error < self.tolerance:
            if self.below_since is None:
                self.below_since = stamp_s
        else:
            self.below_since = None

    def on_diagnostics(self, values):
        """Record the controller's latest /diagnostics key-values."""
        self.diagnostics = values

    def stat(self, prefix):
        """Return the controller's diagnostics value whose key starts with ``prefix``."""
        for key, value in self.diagnostics.items():
            if key.startswith(prefix):
                return value
        return '-'

    @property
    def converged(self):
        """Whether the error has stayed below the tolerance for ``settle_time`` (stop rule)."""
        return (self.below_since is not None
                and self.time - self.below_since >= self.settle_time - 1e-9
                and self.time >= self.not_before - 1e-9)

    def tracking(self):
        """
        Return (RMS, max, states counted) of the tracking error after the first lap, or None.

        None when not tracking or no state came after the first lap.
        """
        if self.tracked is None:
            return None
        window = np.asarray(self.tracking_errors)[np.asarray(self.times) >= self.tracked[2]]
        if not window.size:
            return None
        return float(np.sqrt(np.mean(window ** 2))), float(window.max()), int(window.size)

    def convergence(self):
        """
        Return (tick, time [s]) of convergence by the rule ``plot --convergence`` uses, or None.

        Tick k is the k-th state seen (state 0 = x0), its time the state's stamp since state
        0: :func:`gradnmpc_ros.logs.timeline.convergence_tick` over the errors seen.
        """
        from gradnmpc_ros.logs.timeline import convergence_tick
        tick = convergence_tick(self.errors, self.tolerance)
        return None if tick is None else (tick, self.times[tick])


def watcher(watch, labels, controller_name='/controller', config_name='the model',
            follow_recorder=False):
    """
    Make the rclpy node that feeds ``watch`` (imported lazily: no rclpy at import).

    Returns ``(node, drain)``. The node subscribes to ``state`` (every message: the convergence
    test; raw, the simulator's layout for the model's state ``labels`` read in place) and to
    ``/diagnostics`` (about 1 Hz: the controller's own compute-time and input statistics), and
    to nothing at the tick rate besides. No executor spins it: ``drain()`` takes what has
    arrived (the middleware's threads receive and acknowledge meanwhile), a batch at a time,
    so that the watcher costs a lockstep run on a small machine no wake-up per step: as a
    callback per state it took 0.3 ms of the two cores for every step of the loop.
    ``follow_recorder`` also takes the recorder's reports of what it has stored
    (``recorder/stored``) into ``watch.stored_stamp_ns``.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    from std_msgs.msg import Int64MultiArray

    from gradnmpc_ros.ros import conversions, OUTPUT_QOS, PROGRESS_QOS, PROGRESS_TOPIC

    node = Node('experiment', start_parameter_services=False)
    reader = conversions.JointStateReader(labels)
    # Transient local: state 0 arrives even if this reader's side of the match completes late.
    # The history holds what arrives between two drains (WATCH_DEPTH states; a drain every
    # 20 ms, or after a stop, while lockstep runs up to a few thousand steps a second).
    state_qos = QoSProfile(depth=WATCH_DEPTH, reliability=OUTPUT_QOS.reliability,
                           durability=OUTPUT_QOS.durability)
    states = node.create_subscription(JointState, 'state', _taken_only, state_qos, raw=True)
    diagnostics = node.create_subscription(DiagnosticArray, '/diagnostics', _taken_only, 100)
    stored = node.create_subscription(Int64MultiArray, PROGRESS_TOPIC, _taken_only,
                                      PROGRESS_QOS) if follow_recorder else None

    def drain():
        for raw in _take_all(states):
            try:
                stamp_ns, position, _ = reader.read(raw)
            except Exception:  # bytes that do not deserialize: not a state of this run
                continue
            if len(position) != len(watch.goal):  # another model's simulator
                watch.foreign = (f'another node publishes /state on this domain (a state '
                                 f'of {len(position)} values, where {config_name} has '
                                 f'{len(watch.goal)})')
                continue
            watch.on_state(stamp_ns * 1e-9, position)
            watch.last_stamp_ns = stamp_ns
        for msg in _take_all(stored) if stored is not None else ():
            watch.stored_stamp_ns = max(watch.stored_stamp_ns, int(msg.data[0]))
        for msg in _take_all(diagnostics):
            for status in msg.status:
                if status.name.startswith(controller_name + ':'):
                    watch.on_diagnostics({kv.key: kv.value for kv in status.values})

    return node, drain


def _taken_only(msg):
    """Refuse a callback: the watcher's subscriptions are taken from by ``drain`` alone."""
    raise AssertionError('the watcher is not spun')


def _take_all(subscription):
    """Return every message waiting in ``subscription`` (raw bytes for a raw one), in order."""
    taken = []
    with subscription.handle:
        while True:
            item = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            if item is None:
                return taken
            taken.append(item[0])


def foreign_publishers(node, expected):
    """
    Return why the run's topics are not the run's own, or None.

    ``expected`` maps a topic to how many publishers the run has on it so far; one more (a
    ``sim`` or ``controller`` of another run on the same domain) is named with its node.
    """
    for topic, count in expected.items():
        infos = node.get_publishers_info_by_topic(topic)
        if len(infos) > count:
            names = sorted({f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos})
            return (f'another node publishes /{topic.lstrip("/")} on this domain (publishers: '
                    f'{", ".join(names)}; the run has {count})')
    return None
