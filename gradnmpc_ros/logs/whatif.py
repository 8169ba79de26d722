"""
The what-if mode of ``replay``: a new controller fed the recorded states, recorded beside them.

:func:`run_whatif` starts the ``controller`` executable in ``/whatif`` with the recorded
controller parameters (and the ``--set`` overrides, and every recorded parameter change at its
time), replays only its inputs (``state`` or ``odom``, ``goal``; ``plan`` and ``reference``, the
references a tracking run was sent, at their log times) and writes a new log holding
every original message plus the what-if controller's topics under ``/whatif/`` on the original
time line, so that ``plot`` overlays the two runs.
"""

import argparse
import os
from pathlib import Path
import signal
import sys
import tempfile
import threading
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

from gradnmpc_ros import processes
from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs.mcap_io import LogReader
from gradnmpc_ros.logs.recording import message_class, offered_profile, subscription_qos
from gradnmpc_ros.logs.replayer import MATCH_GRACE, Replayer, ReplayError, wait_until
from gradnmpc_ros.logs.sink import LogSink
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
import yaml

WHATIF_NAMESPACE = '/whatif'
INTERRUPT_TIMEOUT = 1.5  # [s] for the what-if controller to stop after Ctrl-C (then SIGKILL)


class WhatIfRecorder:
    """
    Record the what-if controller's topics and the original messages into a new log.

    Topics under ``/whatif/`` are subscribed (raw) as they appear; their log time is mapped onto
    the original time line: ``first + (now - wall0) * rate``. The new log holds every recorded
    parameter snapshot at its own log time, and those of ``/whatif/controller``: its initial
    parameters at ``start_ns`` and its parameters after each change applied (:meth:`applied`).
    """

    def __init__(self, node: Node, log: LogReader, output: Path, rate: float,
                 controller_parameters: Dict[str, Any], start_ns: int):
        self.node = node
        self.rate = rate
        self._t0 = None
        self._paused_at = None
        self._start_ns = log.start_ns or 0
        self.states = 0
        self._answers: Dict[str, int] = {}
        writer = mcap_io.LogWriter(output, library='gradnmpc_ros replay --what-if')
        self.sink = LogSink(writer, node.get_logger())
        for stamp, name, params in log.parameter_history():
            self.sink.parameters(name, params, stamp)
        self.controller_parameters = dict(controller_parameters)
        self.sink.parameters(f'{WHATIF_NAMESPACE}/controller', self.controller_parameters,
                             start_ns)
        for topic, info in log.channels.items():
            self.sink.channel(topic, info.type_name, info.qos)
        self.recorded: Dict[str, Any] = {}
        self._timer = node.create_timer(0.1, self._discover)

    def on_start(self, first_ns: int, wall0_ns: int) -> None:
        """Anchor the time mapping when the replay pass starts (or goes on after a pause)."""
        self._t0 = (first_ns, wall0_ns)
        self._paused_at = None

    def pause(self) -> None:
        """
        Stop the clock while the replay waits (:class:`ParameterChanger`) until :meth:`on_start`.

        What arrives meanwhile is stamped with the time of the pause: the time line stays in
        arrival order and goes on from there.
        """
        self._paused_at = self.now()

    def now(self) -> int:
        """Return the current time on the original log's time line [ns] (its start before)."""
        if self._paused_at is not None:
            return self._paused_at
        if self._t0 is None:
            return self._start_ns
        first, wall0 = self._t0
        return first + int((time.monotonic_ns() - wall0) * self.rate)

    def applied(self, stamp: int, values: Dict[str, Any]) -> None:
        """Store the what-if controller's parameters after a change applied at ``stamp``."""
        self.controller_parameters.update(values)
        self.sink.parameters(f'{WHATIF_NAMESPACE}/controller', self.controller_parameters,
                             stamp)

    def answered(self) -> int:
        """Return the number of what-if commands recorded so far."""
        return max(self._answers.values(), default=0)

    def original(self, message: mcap_io.RawMessage) -> None:
        """Copy one original message (called at its replay time)."""
        if message.topic.rstrip('/').split('/')[-1] in ('state', 'odom') and \
                message.topic in self.node.tracks:
            self.states += 1
        self.sink.message(message.topic, message.log_time_ns, message.data,
                          message.publish_time_ns)

    def _discover(self) -> None:
        for topic, types in self.node.get_topic_names_and_types():
            if not topic.startswith(WHATIF_NAMESPACE + '/') or topic in self.recorded:
                continue
            if topic.endswith(('/parameter_events', '/rosout')) or len(types) != 1:
                continue
            infos = self.node.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            try:
                cls = message_class(types[0])
            except ValueError:
                self.recorded[topic] = None
                continue
            offered = [i.qos_profile for i in infos]
            self.sink.channel(topic, types[0], [offered_profile(q) for q in offered])

            is_command = topic.endswith(('/cmd', '/cmd_vel'))

            def on_message(data: bytes, topic=topic, is_command=is_command) -> None:
                if is_command:
                    self._answers[topic] = self._answers.get(topic, 0) + 1
                self.sink.message(topic, self.now(), data)

            self.recorded[topic] = self.node.create_subscription(
                cls, topic, on_message, subscription_qos(offered), raw=True)

    def close(self) -> bool:
        """Finalize the new log; return True if nothing was lost."""
        return self.sink.close()


def controller_command(extra_ros_args: Sequence[str]) -> List[str]:
    """Return the command that starts the ``controller`` executable (as ``ros2 run`` finds it)."""
    marker = Path('share', 'ament_index', 'resource_index', 'packages', 'gradnmpc_ros')
    for prefix in mcap_io.ament_prefixes():
        exe = prefix / 'lib' / 'gradnmpc_ros' / 'controller'
        if (prefix / marker).exists() and exe.is_file():
            return [str(exe), '--ros-args', *extra_ros_args]
    return [sys.executable, '-m', 'gradnmpc_ros.controller_node', '--ros-args', *extra_ros_args]


def controller_history(log: LogReader) -> List[Tuple[int, Dict[str, Any]]]:
    """
    Return the recorded controller's parameter snapshots ``(log_time_ns, values)``, in time order.

    The recorder stores a node's parameters at its start and after every change (metadata
    ``gradnmpc_ros/parameters``); only controller parameters with a value are kept. Of several
    controllers (a fleet) the last one to appear is taken, never a what-if controller.
    """
    from gradnmpc_ros.ros.params import CONTROLLER_PARAMS
    history: Dict[str, List[Tuple[int, Dict[str, Any]]]] = {}
    for stamp, node, values in sorted(log.parameter_history(), key=lambda e: e[0]):
        parts = [p for p in node.split('/') if p]
        if parts and parts[-1] == 'controller' and 'whatif' not in parts:
            history.setdefault(node, []).append((stamp, {
                k: v for k, v in values.items() if k in CONTROLLER_PARAMS.by_name and
                v is not None}))
    return list(history.values())[-1] if history else []


def _in_effect(history: Sequence[Tuple[int, Dict[str, Any]]], at_ns: Optional[int]):
    """Return the values of the last snapshot at or before ``at_ns`` (else the first one)."""
    if not history:
        return {}
    before = [values for stamp, values in history if at_ns is None or stamp <= at_ns]
    return before[-1] if before else history[0][1]


def whatif_parameters(log: LogReader, overrides: Sequence[str],
                      at_ns: Optional[int] = None) -> Dict[str, Any]:
    """
    Return the controller parameters recorded at ``at_ns`` with ``name:=value`` overrides.

    ``at_ns`` is the log time the what-if starts at (default: the log's first message); the
    changes recorded later are applied during the replay (:func:`parameter_changes`). Every
    name must be a controller parameter and every value in its range (the table of
    ``gradnmpc_ros.ros.params``). A log is data, not code: a model the log names is used only
    if it is built in; an import string (``package.module:factory``) is taken only from the
    user's own ``--set model:=...``. The what-if controller answers every replayed state
    exactly once (``tick_on_state``) and acts only once the recorder follows its outputs.

    Raises
    ------
    ReplayError
        For a malformed or unknown override, a value out of range, or a model import string
        that comes from the log.

    """
    from gradnmpc_ros import get_model, model_names
    from gradnmpc_ros.ros.params import CONTROLLER_PARAMS
    params = _in_effect(controller_history(log), log.start_ns if at_ns is None else at_ns)
    given = set_overrides(overrides)
    model = given.get('model', params.get('model', CONTROLLER_PARAMS['model'].default))
    if 'model' not in given and model not in model_names():
        raise ReplayError(f'the log names model {model!r}, which is not built in '
                          f'({", ".join(model_names())}); a log is data, not code: pass '
                          f'--set model:={model} to import it yourself')
    values = {**CONTROLLER_PARAMS.defaults(), **_plain_values(params), **given}
    # Every replayed state answered once; the outputs are transient local, so the recorder
    # gets the first answers even if it subscribes a moment late.
    values.update(FORCED)
    try:
        built = get_model(values['model'], ts=values['ts'])
    except (ValueError, TypeError) as exc:
        raise ReplayError(f'--set model: {exc}') from None
    problem = CONTROLLER_PARAMS.check_values(
        values, {'n': built.state_dim, 'm': built.input_dim})
    if problem is not None:
        raise ReplayError(f'what-if controller parameters: {problem}')
    return values


#: what the what-if controller runs with whatever the log says
FORCED = {'tick_on_state': True, 'wait_for_readers': 0}


def set_overrides(overrides: Sequence[str]) -> Dict[str, Any]:
    """Return ``--set name:=value`` items as table-typed values (ReplayError naming a bad one)."""
    from gradnmpc_ros.ros.params import CONTROLLER_PARAMS, plain_value
    given = {}
    for item in overrides or ():
        name, sep, text = item.partition(':=')
        if not sep or not name:
            raise ReplayError(f'--set {item!r} is not of the form name:=value')
        if name not in CONTROLLER_PARAMS.by_name:
            raise ReplayError(f'--set {name}: not a controller parameter (parameters: '
                              f'{", ".join(sorted(CONTROLLER_PARAMS.by_name))})')
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ReplayError(f'--set {item!r}: value is not YAML ({exc})') from None
        # a value of the wrong kind (0.3 for u_max) is refused in the nodes' words, as `-p` is
        problem = CONTROLLER_PARAMS[name].refusal(plain_value(CONTROLLER_PARAMS[name].type, value))
        if problem is not None:
            raise ReplayError(f'--set {problem}')
        given[name] = value
    return _plain_values(given)


def _plain_values(values: Dict[str, Any]) -> Dict[str, Any]:
    """Bring recorded or given values to the table's types (1 for 1.0, [] untyped)."""
    from gradnmpc_ros.ros.params import CONTROLLER_PARAMS, plain_value
    return {name: plain_value(CONTROLLER_PARAMS[name].type, value)
            for name, value in values.items()}


def parameter_changes(log: LogReader, start: Dict[str, Any], overrides: Sequence[str],
                      at_ns: int, goal_replayed: bool) -> List[Tuple[int, Dict[str, Any]]]:
    """
    Return the controller changes recorded after ``at_ns``: ``[(log_time_ns, {name: value})]``.

    Each is what differs from the values before it (from ``start``, the what-if's initial
    parameters), among the parameters a running controller takes: not the read-only ones, not
    those the user fixed with ``--set``, not ``tick_on_state`` and ``wait_for_readers``, and not
    ``goal`` when the recorded goal topics are replayed (they set it themselves, as they did).
    A change after the log's last message would apply to nothing and is left out.
    """
    from gradnmpc_ros.ros.params import CONTROLLER_PARAMS
    fixed = set(set_overrides(overrides)) | set(FORCED) | ({'goal'} if goal_replayed else set())
    current = dict(start)
    changes = []
    for stamp, values in controller_history(log):
        if stamp <= at_ns or stamp > (log.end_ns or 0):
            continue
        changed = {name: value for name, value in _plain_values(values).items()
                   if name not in fixed and not CONTROLLER_PARAMS[name].read_only and
                   current.get(name) != value}
        if changed:
            current.update(changed)
            changes.append((stamp, changed))
    return changes


class ParameterChanger:
    """
    Apply the recorded parameter changes to the what-if controller at their log times.

    Called before each replayed message (:meth:`Replayer.play`'s ``before``): for every change
    recorded at or before that message's log time, it waits until the controller has answered
    every state replayed so far, sets the parameters through the controller's
    ``set_parameters`` service and waits for the reply, so that the states before the change
    were answered with the old values and every state from it on with the new ones.
    """

    def __init__(self, node: Node, recorder: 'WhatIfRecorder', changes, start_ns: int,
                 stop: threading.Event, timeout: float = 10.0):
        from rcl_interfaces.srv import SetParameters
        self.node = node
        self.recorder = recorder
        self.pending = list(changes)
        self.start_ns = start_ns
        self.stop = stop
        self.timeout = timeout
        self.applied = 0
        self.client = node.create_client(
            SetParameters, f'{WHATIF_NAMESPACE}/controller/set_parameters')

    def __call__(self, message: mcap_io.RawMessage) -> bool:
        """Apply the changes due at ``message``; return whether the replay paused for them."""
        due = []
        while self.pending and self.pending[0][0] <= message.log_time_ns:
            due.append(self.pending.pop(0))
        if due:
            self.recorder.pause()
        for stamp, values in due:
            wait_until(self.stop, 5.0, lambda: self.recorder.answered() >= self.recorder.states)
            self._set(stamp, values)
        return bool(due)

    def _set(self, stamp: int, values: Dict[str, Any]) -> None:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        from gradnmpc_ros.ros.params import CONTROLLER_PARAMS
        when = f't = {(stamp - self.start_ns) * 1e-9:.2f} s'
        request = SetParameters.Request(parameters=[
            Parameter(name, CONTROLLER_PARAMS[name].ros_type, value).to_parameter_msg()
            for name, value in values.items()])
        future = self.client.call_async(request)
        if not wait_until(self.stop, self.timeout, future.done):
            if not self.stop.is_set():
                print(f'replay: warning: the what-if controller did not answer the recorded '
                      f'change at {when} within {self.timeout:g} s', file=sys.stderr)
            return
        results = dict(zip(values, future.result().results))
        refused = [f'{name}: {result.reason}' for name, result in results.items()
                   if not result.successful]
        if refused:
            print(f'replay: warning: the what-if controller refused the recorded change at '
                  f'{when} ({"; ".join(refused)})', file=sys.stderr)
        taken = {name: value for name, value in values.items() if results[name].successful}
        if taken:
            self.applied += 1
            self.recorder.applied(stamp, taken)
            self.node.get_logger().info(f'recorded change at {when} applied: ' + ', '.join(
                f'{name} {value}' for name, value in taken.items()))


def whatif_inputs(log: LogReader, interface: str) -> List[str]:
    """Return the recorded topics the what-if controller subscribes to (state first)."""
    wanted = ('state', 'goal') if interface == 'vector' else ('odom', 'goal', 'goal_pose')
    wanted += ('plan', 'reference')  # the references it was sent (a tracking run)
    found = [t for t in log.channels if t.rstrip('/').split('/')[-1] in wanted and
             WHATIF_NAMESPACE.strip('/') not in t.split('/')]
    if not any(t.rstrip('/').split('/')[-1] == wanted[0] for t in found):
        raise ReplayError(f'{log.path}: no {wanted[0]} topic to replay into a what-if '
                          f'controller with interface {interface!r}')
    return sorted(found, key=lambda t: t.rstrip('/').split('/')[-1] != wanted[0])


def run_whatif(log: LogReader, output: Path, options: argparse.Namespace,
               stop: threading.Event, signals: Optional[processes.SignalFlag] = None) -> int:
    """
    Run the what-if experiment; return the exit code (no output file is left on failure).

    The controller starts with the parameters recorded at the first replayed state and takes
    each later recorded change at its log time (:class:`ParameterChanger`). Interrupted
    (``signals`` caught SIGINT or SIGTERM), the log written so far is kept, one line says when,
    and the exit code is 130 (143 for SIGTERM).
    """
    first_ns = (log.start_ns or 0) + int(options.start_offset * 1e9)
    params = whatif_parameters(log, options.set, first_ns)
    inputs = whatif_inputs(log, params['interface'])
    state_topic = inputs[0]
    goal_replayed = any(t.rstrip('/').split('/')[-1] in ('goal', 'goal_pose') for t in inputs)
    changes = parameter_changes(log, params, options.set, first_ns, goal_replayed)
    node = Replayer(log, topics=inputs, clock=False)
    recorder = WhatIfRecorder(node, log, output, options.rate, params, first_ns)
    changer = ParameterChanger(node, recorder, changes, log.start_ns or 0, stop)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    handle, params_file = tempfile.mkstemp(prefix='whatif_', suffix='.yaml')
    with os.fdopen(handle, 'w') as stream:
        yaml.safe_dump({'/**/controller': {'ros__parameters': params}}, stream)
    remaps = []
    for topic in inputs:
        remaps += ['-r', f'{topic.rstrip("/").split("/")[-1]}:={topic}']
    command = controller_command(['-r', f'__ns:={WHATIF_NAMESPACE}', '-r', '__node:=controller',
                                  '--params-file', params_file, *remaps,
                                  *options.controller_arg])
    node.get_logger().info(f'what-if controller: {" ".join(command)}'
                           + (f' ({len(changes)} recorded parameter change(s) to apply)'
                              if changes else ''))
    child = processes.start(command)
    code, failed, played = 0, True, False
    last = [None]

    def replayed(message):
        last[0] = message.log_time_ns
        recorder.original(message)
    try:
        ready = wait_until(stop, 30.0, lambda: child.poll() is not None or (
            node.matched() and any(
                t.endswith(('/cmd', '/cmd_vel')) for t, s in recorder.recorded.items() if s)))
        if child.poll() is not None:
            raise ReplayError(f'the what-if controller exited with {child.returncode} before '
                              f'the replay started')
        if not ready and not stop.is_set():
            raise ReplayError('the what-if controller did not subscribe to '
                              f'{", ".join(inputs)} within 30 s')
        if not stop.is_set():
            stop.wait(MATCH_GRACE)
        if not stop.is_set():
            played = True
            node.play(stop, options.rate, options.start_offset, False, replayed,
                      recorder.on_start, changer)
            wait_until(stop, 5.0, lambda: recorder.answered() >= recorder.states)
        failed = not played
    finally:
        processes.stop([child], INTERRUPT_TIMEOUT if stop.is_set() else 10.0)
        executor.shutdown(timeout_sec=1.0)
        spinner.join(1.0)  # a node destroyed under a running wait aborts the process at exit
        if not recorder.close():
            code = 1
        os.unlink(params_file)
        node.destroy_node()
        if failed:
            output.unlink(missing_ok=True)
    if signals is not None and signals.signum is not None:
        name = signal.Signals(signals.signum).name
        if not played:
            print(f'replay: what-if interrupted ({name}) before the replay started; no log '
                  'written', file=sys.stderr)
        else:
            at = 0.0 if last[0] is None else (last[0] - (log.start_ns or 0)) * 1e-9
            print(f'replay: what-if interrupted ({name}) at t = {at:.2f} s of '
                  f'{((log.end_ns or 0) - (log.start_ns or 0)) * 1e-9:.2f} s; partial log '
                  f'{output} ({recorder.states} states replayed, {recorder.answered()} what-if '
                  'commands)', file=sys.stderr)
        return signals.exit_code
    recorded = sorted(t for t, s in recorder.recorded.items() if s)
    applied = f', {changer.applied} recorded parameter change(s) applied' if changes else ''
    print(f'replay: what-if log {output} ({recorder.states} states of {state_topic} replayed, '
          f'{recorder.answered()} what-if commands{applied}; recorded {", ".join(recorded)})')
    return code
