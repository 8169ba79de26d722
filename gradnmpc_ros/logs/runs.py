"""
The plottable content of a log: its runs' states, inputs and controller metrics on one time line.

A log holds one run, or two when ``replay --what-if`` wrote it (the original and the what-if
controller, topics under ``whatif/``). Times are seconds of the run, on the simulator's clock
when the states are stamped (a lockstep run goes faster than real time). No matplotlib here.
"""

from dataclasses import dataclass, field, replace
import math
from pathlib import Path
import re
from typing import Any, Dict, List, Optional, Sequence, Tuple

from gradnmpc_ros.logs.mcap_io import LogReader
import numpy as np


METRICS = ('predicted_error', 'predicted_error_before', 'state_error', 'step_size', 'sigma_min',
           'compute_time', 'open_loop', 'tracking_error')
WHATIF = 'whatif'

Series = Tuple[np.ndarray, np.ndarray]


class PlotError(ValueError):
    """A log holds nothing that can be plotted, or the output cannot be written."""


@dataclass
class Run:
    """
    The plottable content of one run of a log.

    Times are seconds since the log's first state message (else its first message). ``states``
    is (K, n) with ``state_names`` (n,); ``inputs`` is (L, m); ``metrics`` maps a controller
    metric name (``predicted_error``, ``state_error``, ``tracking_error``, ...) to ``(t,
    values)``; ``u_max`` is (m,) or None when unconstrained. ``reference`` is the last reference
    sent to the controller (:class:`LoggedReference`), or None.
    """

    path: Path
    name: str
    state_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    states: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    state_names: Tuple[str, ...] = ()
    input_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    inputs: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    metrics: Dict[str, Series] = field(default_factory=dict)
    odom_xy: Optional[Series] = None
    goal: Optional[np.ndarray] = None
    u_max: Optional[np.ndarray] = None
    parameters: Dict[str, Dict[str, Any]] = field(default_factory=dict)
    truncated: bool = False
    odom_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    window: Optional[Tuple[float, float]] = None
    reference: Optional['LoggedReference'] = None

    def within(self, start: float, end: float) -> 'Run':
        """
        Return a copy holding only the samples in ``[start, end]`` seconds, with that window.

        The figures draw the copy's time axes over the window (``end`` is cut to the run's last
        sample); the goal, bounds and parameters are kept.
        """
        def cut(t: np.ndarray) -> np.ndarray:
            return (t >= start) & (t <= end)

        keep_s, keep_u, keep_o = cut(self.state_t), cut(self.input_t), cut(self.odom_t)
        odom = None if self.odom_xy is None else tuple(
            v[keep_o] if len(v) == len(keep_o) else v for v in self.odom_xy)
        return replace(
            self, state_t=self.state_t[keep_s], states=self.states[keep_s],
            input_t=self.input_t[keep_u], inputs=self.inputs[keep_u], odom_xy=odom,
            odom_t=self.odom_t[keep_o],
            metrics={name: (t[cut(t)], v[cut(t)]) for name, (t, v) in self.metrics.items()},
            window=(float(start), float(min(end, run_duration(self)))))

    @property
    def empty(self) -> bool:
        """Return whether the run has neither states, inputs nor metrics."""
        return not (len(self.state_t) or len(self.input_t)
                    or any(len(t) for t, _ in self.metrics.values()))

    def state_error(self) -> Optional[Series]:
        """
        Return the actual state error ``||x_k - x_d||`` per tick.

        The recorded ``controller/state_error`` if present, else computed from ``state`` and the
        goal (recorded goal topic or parameter, else the origin).
        """
        if 'state_error' in self.metrics:
            return self.metrics['state_error']
        return self.distance_to_goal()

    def distance_to_goal(self) -> Optional[Series]:
        """Return ``||x_k - x_d||`` of every recorded state (goal: recorded, else 0), or None."""
        if not len(self.state_t):
            return None
        goal = np.zeros(self.states.shape[1]) if self.goal is None or \
            len(self.goal) != self.states.shape[1] else self.goal
        return self.state_t, np.linalg.norm(self.states - goal, axis=1)


@dataclass
class LoggedReference:
    """
    A reference a run's controller was sent, as the log holds it (``plan`` or ``reference``).

    ``names`` label the columns of ``states`` (x, y for a plan); ``t`` [s of the run] are the
    points' times, None for a plan without stamps (timed by the controller at ``path_speed``).
    Time zero is the message's header stamp, else the state the log holds before it (the
    controller's is the next tick's: the same when it came before the first state, as an
    experiment sends it, else one tick earlier).
    """

    names: Tuple[str, ...]
    states: np.ndarray
    t: Optional[np.ndarray] = None


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _logged_reference(role: str, msg: Any, zero: float, state_zero_ns: int,
                      names: Sequence[str]) -> Optional[LoggedReference]:
    """Return the reference of a plan or trajectory message (None if empty or not states)."""
    header = _stamp_ns(msg.header.stamp)
    if header:
        zero = (header - state_zero_ns) * 1e-9
    if role == 'plan':
        if not msg.poses:
            return None
        xy = np.array([[p.pose.position.x, p.pose.position.y] for p in msg.poses])
        stamps = np.array([_stamp_ns(p.header.stamp) for p in msg.poses], dtype=np.int64)
        timed = len(stamps) > 1 and bool(np.all(np.diff(stamps) > 0))
        base = header or int(stamps[0])
        return LoggedReference(('x', 'y'), xy, zero + (stamps - base) * 1e-9 if timed else None)
    if not msg.points or sorted(msg.joint_names) != sorted(names):
        return None
    order = [list(msg.joint_names).index(name) for name in names]
    states = np.array([list(point.positions) for point in msg.points])[:, order]
    return LoggedReference(tuple(names), states, zero + np.array(
        [_stamp_ns(point.time_from_start) for point in msg.points]) * 1e-9)


def _role(topic: str, whatif: bool) -> Optional[str]:
    """Return what a topic is for a run (``state``, ``cmd``, a metric, ...), or None."""
    parts = [p for p in topic.split('/') if p]
    if (WHATIF in parts) != whatif:
        return None
    if len(parts) >= 2 and parts[-2] in ('controller', 'whatif_controller') and \
            parts[-1] in METRICS + ('command',):
        return parts[-1]
    if parts and parts[-1] in ('state', 'cmd', 'odom', 'goal', 'plan', 'reference') and \
            (len(parts) < 2 or parts[-2] != 'controller'):
        return parts[-1]
    return None


def _as_rows(values: List[Sequence[float]]) -> np.ndarray:
    width = max((len(v) for v in values), default=0)
    out = np.full((len(values), width), np.nan)
    for i, v in enumerate(values):
        out[i, :len(v)] = v
    return out


def _u_max(parameters: Dict[str, Dict[str, Any]], whatif: bool) -> Optional[np.ndarray]:
    for node, params in parameters.items():
        parts = [p for p in node.split('/') if p]
        if not parts or not parts[-1].endswith('controller') or (WHATIF in parts) != whatif:
            continue
        value = params.get('u_max')
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value]
        if isinstance(value, list) and value and all(
                isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in value):
            return np.asarray(value, dtype=float)
    return None


def _param_goal(parameters: Dict[str, Dict[str, Any]], whatif: bool) -> Optional[np.ndarray]:
    for node, params in parameters.items():
        parts = [p for p in node.split('/') if p]
        if parts and parts[-1].endswith('controller') and (WHATIF in parts) == whatif:
            goal = params.get('goal')
            if isinstance(goal, list) and goal:
                return np.asarray(goal, dtype=float)
            try:
                from gradnmpc_ros import get_model, model_names
                # A log is data, not code: only a built-in model named by the log is built,
                # never an import string it holds.
                if params.get('model') not in model_names():
                    return None
                return np.asarray(get_model(params['model']).default_goal, dtype=float)
            except Exception:  # noqa: BLE001 - no core or an unknown model: fall back to 0
                return None
    return None


def short_name(stem: str) -> str:
    """Return a log's label: its file stem without the ``-YYYYmmdd-HHMMSS[-N]`` time stamp."""
    return re.sub(r'-\d{8}-\d{6}(-\d+)?$', '', stem) or stem


def load_runs(path, allow_truncated: bool = False) -> List[Run]:
    """
    Read the runs of a log: the recorded run, plus the what-if run if the log has one.

    Raises
    ------
    LogError
        If the file is missing, empty, not MCAP, corrupt or (unless allowed) truncated.
    PlotError
        If the log holds no state, input or controller metric.

    """
    log = LogReader(path, allow_truncated=allow_truncated)
    parameters = log.parameters()
    collected: Dict[bool, Dict[str, List[Tuple[int, Any]]]] = {False: {}, True: {}}
    # Messages are placed by their publish time (the writer's send time): a recorder that
    # joined late receives the nodes' history in a burst, so receive times bunch up and mix
    # the topics' order, while send times keep the run's own order.
    for raw in log.raw_messages():
        for whatif in (False, True):
            role = _role(raw.topic, whatif)
            if role is not None:
                collected[whatif].setdefault(role, []).append(
                    (raw.publish_time_ns or raw.log_time_ns, log.decode(raw)))
    starts = [t for parts in collected.values() for items in parts.values() for t, _ in items]
    if not starts:
        raise PlotError(f'{path}: nothing to plot (no state, cmd or controller metric topic '
                        f'among {sorted(log.channels) or "no topics"})')
    # Time 0 is the first state of the run (the plant's start), else the first message.
    states = [items[0][0] for parts in collected.values() for role, items in parts.items()
              if role == 'state']
    t0 = min(states) if states else min(starts)
    clock = _simulated_clock(collected[False].get('state', []))
    stem = short_name(Path(path).stem)
    runs = []
    for whatif in (False, True):
        found = collected[whatif]
        if not found:
            continue
        run = Run(Path(path), f'{stem} (what-if)' if whatif else stem,
                  parameters=parameters, truncated=log.truncated)
        seconds = {role: clock(np.array([t for t, _ in items]), t0)
                   for role, items in found.items()}
        if 'state' in found:
            run.state_t = seconds['state']
            run.states = _as_rows([list(m.position) for _, m in found['state']])
            run.state_names = tuple(found['state'][-1][1].name)
        # the inputs: the controller's latched history of its commands (every one from the
        # first, however late the recorder matched), else what the log holds of cmd
        source = 'command' if 'command' in found else 'cmd'
        if source in found:
            run.input_t = seconds[source]
            run.inputs = _as_rows([list(m.data) for _, m in found[source]])
        if 'odom' in found:
            run.odom_t = seconds['odom']
            run.odom_xy = (np.array([m.pose.pose.position.x for _, m in found['odom']]),
                           np.array([m.pose.pose.position.y for _, m in found['odom']]))
        for name in METRICS:
            if name in found:
                run.metrics[name] = (seconds[name],
                                     np.array([float(m.data) for _, m in found[name]]))
        if 'goal' in found and len(found['goal'][-1][1].data):
            run.goal = np.asarray(list(found['goal'][-1][1].data), dtype=float)
        else:
            run.goal = _param_goal(parameters, whatif)
        run.u_max = _u_max(parameters, whatif)
        sent = found.get('plan', []) + found.get('reference', [])
        if sent:
            role = 'plan' if 'plan' in found and (
                'reference' not in found or found['plan'][-1][0] >= found['reference'][-1][0]) \
                else 'reference'
            at, msg = found[role][-1]
            first = found.get('state', [(0, None)])[0][1]
            run.reference = _logged_reference(
                role, msg, float(clock(np.array([at]), t0)[0]),
                _stamp_ns(first.header.stamp) if first is not None else 0, run.state_names)
        runs.append(run)
    return runs


def _simulated_clock(states: List[Tuple[int, Any]]):
    """
    Return a map from log times [ns] to seconds of the run, on the simulator's time line.

    A lockstep run goes faster than real time, so the log (receive) time is not the plant's
    time: every message is dated by the stamp of the last state received before it (a command
    or metric of tick k follows state k), and time 0 is the first state's stamp. Without
    stamped states (or with stamps that go back) the log time since ``t0`` is used.
    """
    log_ns = np.array([t for t, _ in states], dtype=np.int64)
    stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                       for _, m in states], dtype=np.int64)
    simulated = len(stamps) > 1 and np.all(np.diff(stamps) >= 0) and stamps[-1] > stamps[0]

    def clock(times_ns: np.ndarray, t0: int) -> np.ndarray:
        if not simulated:
            return (times_ns - t0) * 1e-9
        index = np.clip(np.searchsorted(log_ns, times_ns, side='right') - 1, 0, None)
        return (stamps[index] - stamps[0]) * 1e-9
    return clock


def run_model(run: Run) -> str:
    """Return the model the run's controller or simulator named, or ''."""
    for node, params in run.parameters.items():
        if node.rstrip('/').split('/')[-1].endswith(('controller', 'sim')):
            if isinstance(params.get('model'), str):
                return params['model']
    return ''


def run_period(run: Run) -> float:
    """Return the run's sampling period ts: the recorded parameter, else the state spacing."""
    for params in run.parameters.values():
        ts = params.get('ts')
        if isinstance(ts, (int, float)) and not isinstance(ts, bool) and ts > 0:
            return float(ts)
    for t in (run.state_t, run.input_t):
        if len(t) > 2:
            return float(np.median(np.diff(t)))
    return math.inf


def run_duration(run: Run) -> float:
    """Return the time of the run's last sample [s] (0 for an empty run)."""
    ends = [t[-1] for t in [run.state_t, run.input_t] + [s[0] for s in run.metrics.values()]
            if len(t)]
    return max(ends, default=0.0)


def distinct(runs: Sequence[Run]) -> List[Run]:
    """
    Drop a run that is drawn already (the original run of a what-if log given next to its log).

    Two runs are the same if they hold the same states and inputs; the first one is kept.
    """
    kept: List[Run] = []
    for run in runs:
        if not any(_same(run, other) for other in kept):
            kept.append(run)
    return kept


def _same(a: Run, b: Run) -> bool:
    if a.states.shape != b.states.shape or a.inputs.shape != b.inputs.shape:
        return False
    if not (len(a.state_t) or len(a.input_t)):
        return False
    return bool(np.array_equal(a.states, b.states, equal_nan=True)
                and np.array_equal(a.inputs, b.inputs, equal_nan=True))
