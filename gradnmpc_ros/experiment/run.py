"""
Bring a run's nodes up on a domain of their own, watch it to its end, stop them, judge it.

The three nodes run as separate processes (the installed executables, each in its own process
group with the config as ``--params-file``: :class:`gradnmpc_ros.processes.Child`); the watcher
(:mod:`.watch`) stops the run, and :mod:`.verdict` says what it came to.
"""

import math
import os
import pathlib
import signal
import sys
import time

from gradnmpc_ros import processes
from gradnmpc_ros.experiment.verdict import (EXIT_BAD_CONFIG, EXIT_CONVERGED, EXIT_INCOMPLETE,
                                             EXIT_NOT_CONVERGED, incomplete, log_losses, REFUSED,
                                             summary)
from gradnmpc_ros.experiment.watch import foreign_publishers, Watch, watcher
from gradnmpc_ros.processes import Child, executable, stop_children
import yaml

INTERRUPT_TIMEOUT = 1.5  # [s] for every child to stop after Ctrl-C (then SIGKILL)
#: [s, wall] a real-time run's longest wait at its end for the recorder to store the last state
RECORDER_CATCH_UP = 10.0


class Refused(RuntimeError):
    """The run's topics have a publisher that is not the run's: its results would be another's."""


def _pair_parameters(work_dir, lockstep, sim_readers, controller_readers):
    """Write the per-node settings of a one-process run to a params file; return its path."""
    path = pathlib.Path(work_dir, 'pair.yaml')
    path.write_text(yaml.safe_dump({
        '/sim': {'ros__parameters': {'lockstep': lockstep, 'wait_for_readers': sim_readers}},
        '/controller': {'ros__parameters': {'tick_on_state': lockstep,
                                            'wait_for_readers': controller_readers}}}))
    return str(path)


def _send_reference(node, sent, controller, readers, wait, timeout):
    """
    Send the run's reference to the controller before the first state; wait until it took it.

    Latched, to the controller and the recorder (``readers`` subscribers), sent again every
    2 s until the controller says it follows it (before state 0 a new one only replaces it);
    a refusal stops the run with the controller's line.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    publisher = node.create_publisher(type(sent.message), sent.topic, qos)
    wait(lambda: publisher.get_subscription_count() >= readers, timeout,
         f'the controller subscribing {sent.topic}')
    sent_at = [-math.inf]

    def taken():
        text = controller.log_path.read_text(errors='replace')
        refused = [line for line in text.splitlines() if f'{sent.topic} refused' in line]
        if refused:
            raise RuntimeError(f'the controller refused the reference: {refused[0]}')
        if f'{sent.topic}: tracking ' in text:
            return True
        if time.monotonic() > sent_at[0] + 2.0:
            publisher.publish(sent.message)
            sent_at[0] = time.monotonic()
        return False
    wait(taken, timeout, f'the controller taking the reference on {sent.topic}')


def _join_domain(domain_id):
    """
    Put this process and its children on the run's domain; return (description, restore).

    ``domain_id`` None holds a private domain (:mod:`gradnmpc_ros.ros.isolation`), else the
    given ID is used as it is (shared: the foreign-publisher check guards it).
    """
    from gradnmpc_ros.ros import isolation
    saved = {key: os.environ.get(key) for key in
             ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS')}
    if domain_id is None:
        private = isolation.private_domain()
        private.apply()
        where = private.describe()
    else:
        private = None
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
        where = (f'ROS_DOMAIN_ID {domain_id} (shared: refused if another node publishes the '
                 "run's topics)")

    def restore():
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        if private is not None:
            private.release()
    return where, restore


def run(config, mode, record_path, work_dir, out=sys.stdout, one_process=False,
        domain_id=None, managed=False):
    """
    Bring the nodes up, watch to convergence or the limit, stop them; return the exit code.

    ``one_process`` runs the simulator and the controller in one ``fleet --robots 1 --prefix
    ''`` process (same node names, topics and parameters; still over DDS, without the hop
    between processes, which makes lockstep about twice as fast).

    The run is on a private domain of its own (printed first), or on ``domain_id`` if given;
    either way a second publisher of ``state``, ``cmd`` or ``/clock`` (another run's node)
    stops it, refused with the reason (exit 2).

    ``managed`` runs the nodes as lifecycle nodes (``--managed``) and brings each up through
    its lifecycle services, as a lifecycle manager would: the controller configured and
    active before the simulator starts, as the plain nodes are.
    """
    from gradnmpc_ros.ros.isolation import NoFreeDomain
    try:
        where, restore_domain = _join_domain(domain_id)
    except NoFreeDomain as error:
        print(f'experiment: {error}', file=sys.stderr)
        return EXIT_BAD_CONFIG
    print(f'experiment: running on {where}', file=out, flush=True)
    try:
        return _run_nodes(config, mode, record_path, work_dir, out, one_process, managed)
    finally:
        restore_domain()


def _run_nodes(config, mode, record_path, work_dir, out, one_process, managed):
    """Run the experiment on the domain joined (:func:`run`); return the exit code."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from gradnmpc_ros.ros.lifecycle import request_transition

    lockstep = mode == 'lockstep'
    exp = config.experiment
    params = ['--ros-args', '--params-file', config.path.resolve()]
    sim_args = params + ['-p', f'lockstep:={str(lockstep).lower()}']
    ctrl_args = params + ['-p', f'tick_on_state:={str(lockstep).lower()}']
    sent = None
    if config.reference is not None:
        from gradnmpc_ros.core.tracks import first_lap_end
        from gradnmpc_ros.experiment.track import message
        sent = message(config, config.reference_section)
        if sent.path_speed is not None:
            ctrl_args += ['-p', f'path_speed:={sent.path_speed!r}']
    exes = {name: executable(name) for name in ('sim', 'controller')
            + (('fleet',) if one_process else ()) + (('record',) if record_path else ())}
    watch = Watch(config.goal, config.controller['ts'], exp['tolerance'], exp['settle_time'],
                  exp['max_time'])
    if sent is not None:
        watch.follow(config.model, sent.reference,
                     first_lap_end(sent.reference, config.reference_section))
    # Our own handlers: Ctrl-C (or SIGTERM) interrupts the main thread, which stops the
    # children; rclpy's handler would only shut the watcher down and leave them running.
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    previous = processes.raise_on_signals()
    # In real time the recorder is not in the loop: the run waits at its end until the
    # recorder has stored the last state seen (at most RECORDER_CATCH_UP s), then stops.
    catch_up = bool(record_path) and not lockstep
    node, drain = watcher(watch, config.model.state_labels, config_name=config.model.name,
                          follow_recorder=catch_up)
    manager = rclpy.create_node('experiment_lifecycle') if managed else None
    children = {}
    reason = 'time limit'
    converged = False
    signum = None
    try:
        def check_foreign():
            expected = {'state': int('sim' in children or 'fleet' in children),
                        'cmd': int('controller' in children or 'fleet' in children),
                        '/clock': int(lockstep and ('sim' in children or 'fleet' in children))}
            problem = watch.foreign or foreign_publishers(node, expected)
            if problem is not None:
                raise Refused(REFUSED + problem)

        def wait(predicate, timeout, what):
            deadline = time.monotonic() + timeout
            while True:
                check_foreign()
                drain()
                check_foreign()
                if predicate():
                    return
                for child in children.values():
                    if not child.alive():
                        raise RuntimeError(f'{child.name} exited ({child.process.returncode}): '
                                           f'{child.tail()}')
                if time.monotonic() > deadline:
                    raise RuntimeError(f'timed out waiting for {what}')
                time.sleep(0.02)

        def start(name, argv):
            flag = ['--managed'] if managed and name != 'recorder' else []
            children[name] = Child(name, argv[:1] + flag + argv[1:], work_dir)

        def bring_up(process, *names):  # managed: configure and activate, each in turn
            for name in names if managed else ():
                for label in ('configure', 'activate'):
                    alive = children[process].alive
                    if not request_transition(manager, f'/{name}', label,
                                              exp['startup_timeout'], alive):
                        raise RuntimeError(f'{name}: {label} failed: '
                                           f'{children[process].tail()}')

        if record_path:
            record_path.parent.mkdir(parents=True, exist_ok=True)
            start('recorder', [exes['record'], '--output', record_path,
                               '--ros-args', '-r', '__node:=recorder'])
            wait(lambda: 'recorder' in node.get_node_names(), exp['startup_timeout'],
                 'the recorder')
        # The controller (and the recorder) come up first (the controller compiles its kernels
        # before it subscribes); the simulator publishes state 0 (and, in real time, starts
        # stepping) only once the controller, the watcher and the recorder all follow `state`,
        # so state 0 = x0 is the first state of the log and of the summary: one time line.
        readers = 2 + bool(record_path)
        if one_process:
            start('fleet', [exes['fleet'], '--robots', '1', '--prefix', ''] + params
                  + ['--params-file', _pair_parameters(work_dir, lockstep, readers,
                                                       int(bool(record_path)))])
            bring_up('fleet', 'controller', 'sim')
        else:
            start('controller', [exes['controller']] + ctrl_args
                  + ['-p', f'wait_for_readers:={int(bool(record_path))}'])
            bring_up('controller', 'controller')
            wait(lambda: node.count_subscribers('state') >= readers, exp['startup_timeout'],
                 'the controller')
            if sent is not None:
                _send_reference(node, sent, children['controller'], 1 + bool(record_path),
                                wait, exp['startup_timeout'])
            start('sim', [exes['sim']] + sim_args + ['-p', f'wait_for_readers:={readers}',
                                                     '-p', 'wait_for_recorder:='
                                                     f'{str(bool(record_path)).lower()}'])
            bring_up('sim', 'sim')
        wait(lambda: watch.states > 0, exp['startup_timeout'], 'the first state of the run')
        while True:
            time.sleep(0.02)
            drain()
            check_foreign()
            if watch.converged:
                # the controller's statistics of the whole run come with its final /diagnostics
                # report, published as it stops (ControllerNode.final_report) and drained after
                converged, reason = True, ''
                break
            if watch.time is not None and watch.time >= exp['max_time']:
                reason = f'time limit {exp["max_time"]:g} s reached'
                break
            if time.monotonic() - watch.last_state_wall > exp['stall_timeout']:
                reason = f'no state for {exp["stall_timeout"]:g} s'
                break
            dead = [c for c in children.values() if not c.alive()]
            if dead:
                reason = f'{dead[0].name} exited ({dead[0].process.returncode}): {dead[0].tail()}'
                break
        started, target = time.monotonic(), watch.last_stamp_ns or 0
        said = False
        while catch_up and watch.stored_stamp_ns < target and \
                time.monotonic() < started + RECORDER_CATCH_UP and children['recorder'].alive():
            if not said and time.monotonic() > started + 0.5:
                said = True
                print(f'experiment: waiting for the recorder to store the last state (at most '
                      f'{RECORDER_CATCH_UP:g} s)', file=out, flush=True)
            time.sleep(0.02)
            drain()
    except (RuntimeError, TimeoutError) as error:  # Refused too
        reason = str(error)
    except KeyboardInterrupt as stop:
        reason = 'interrupted'
        signum = getattr(stop, 'signum', signal.SIGINT)
    finally:
        # Interrupted: every child at once, within INTERRUPT_TIMEOUT. Otherwise the nodes
        # first, then the recorder, so it stores what they sent last.
        processes.ignore_signals()
        nodes = [children[n] for n in ('sim', 'controller', 'fleet') if n in children]
        recorder = [children['recorder']] if 'recorder' in children else []
        recorded = []
        if reason == 'interrupted':
            stop_children(nodes + recorder, INTERRUPT_TIMEOUT)
        else:
            stop_children(nodes)
            recorded = stop_children(recorder)
        drain()  # what came before and as the nodes stopped (the controller's final report)
        node.destroy_node()
        if manager is not None:
            manager.destroy_node()
        rclpy.try_shutdown()
        processes.restore_signals(previous)
    lost = None
    if recorder and reason != 'interrupted' and not reason.startswith(REFUSED):
        lost = log_losses(record_path, lockstep, config.controller['ts'],
                          watch if converged else None)
        if recorded and recorded[0] != 0:
            lost.insert(0, f'the recorder exited {recorded[0]}')
    print(summary(config, mode, watch, converged, record_path, reason, lost,
                  sent and sent.how), file=out)
    if signum is not None:
        return processes.exit_code(signum)
    if reason.startswith(REFUSED):
        return EXIT_BAD_CONFIG
    if incomplete(lost):
        return EXIT_INCOMPLETE
    return EXIT_CONVERGED if converged else EXIT_NOT_CONVERGED
