"""
The verdict of a run: its one-screen summary, what its log lost, its exit status.

A recorded run's log is checked after it (:func:`log_losses`): a log that lost anything, or does
not show the convergence the watcher saw, is INCOMPLETE LOG, never CONVERGED.
"""

import math

import numpy as np

EXIT_CONVERGED, EXIT_NOT_CONVERGED, EXIT_BAD_CONFIG = 0, 1, 2
EXIT_INCOMPLETE = 3  # the run's log lost part of it, or does not show what the watcher saw
REFUSED = 'refused: '  # how the reason of a refused run starts (exit 2)


def summary(config, mode, watch, converged, log_path, reason, lost=None, sent=''):
    """
    Format the one-screen summary.

    ``lost`` is what the log lost (:func:`log_losses`; None: not checked): anything in it but
    commands kept in the controller's history makes the verdict INCOMPLETE LOG, whatever the
    watcher saw. A tracking run (``watch.tracked``) adds the reference (``sent``: how it was
    sent) and its tracking error after the first lap; its convergence is the end reached.
    """
    ctrl = config.controller
    found = watch.convergence() if converged else None
    if incomplete(lost):
        seen = 'converged as the watcher saw it' if converged else \
            f'did not converge ({reason})'
        verdict = f'INCOMPLETE LOG ({"; ".join(lost)}): the run {seen}, its log does not hold it'
    elif converged:
        verdict = 'CONVERGED'
    elif reason == 'interrupted':
        verdict = 'INTERRUPTED'
    elif reason.startswith(REFUSED):
        verdict = f'REFUSED ({reason[len(REFUSED):]})'
    else:
        verdict = f'NOT CONVERGED ({reason})'
    if reason.startswith(REFUSED):  # what was seen may be the other run's: not shown
        return f'experiment {config.path.name}: {verdict}\n  log              ' + (
            f'{log_path} (not this run alone)' if log_path else 'not recorded')
    ending, tracking = '', []
    if watch.tracked is not None:
        model, reference, counted_from = watch.tracked
        ending = f' (the reference ends at {reference.end_time:.2f} s)'
        measured = watch.tracking()
        what = 'x, y' if model.name == 'unicycle' else 'x'
        tracking = [f'  reference        {len(reference)} points over {reference.end_time:.2f} s: '
                    f'{sent}',
                    '  tracking error   ' + ('- (no state after the first lap)' if measured is None
                                             else f'RMS {measured[0]:.3g}, max {measured[1]:.3g} '
                                             f'after the first lap (|{what} - r(t)| from t = '
                                             f'{counted_from:.2f} s, {measured[2]} states)')]
    lines = [
        f'experiment {config.path.name}: {verdict}',
        f'  model            {config.model.name} (n={config.model.state_dim}, '
        f'm={config.model.input_dim}), ts {ctrl["ts"]:g} s, {mode}',
        f'  backend          {watch.stat("backend")}',
        f'  horizon M        {ctrl["horizon"]}',
        f'  u_max            {ctrl["u_max"] or "unconstrained"}',
        f'  tolerance        |x - x_d| < {watch.tolerance:g} for {watch.settle_time:g} s',
        '  convergence      ' + ('-' if found is None else
                                 f'tick {found[0]}, t = {found[1]:.2f} s') + ending,
        f'  final error      {watch.error:.3g} at t = {(watch.time or 0.0):.2f} s '
        f'({watch.states} states seen)',
        f'  max |u|          {watch.stat("max |u|")}',
        f'  tick compute     mean {watch.stat("mean compute time, last")} ms, '
        f'p99 {watch.stat("p99 compute time, last")} ms over {watch.stat("ticks")} ticks '
        f'({watch.stat("overruns")} overran ts, {watch.stat("halvings")} halvings)',
        f'  log              {log_path or "not recorded"}',
    ]
    lines[7:7] = tracking
    if lost is not None:
        lines.append(f'  log lost         {"; ".join(lost) or "nothing"}')
    return '\n'.join(lines)


def log_losses(path, lockstep, ts, watch=None):
    """
    Return what a run's log lost, as short phrases (an empty list: nothing).

    Read from the log alone: its ``gradnmpc_ros/lost_messages`` record (what the middleware
    dropped before the recorder took it in; the recorder writes it, ``{}`` if nothing, as it
    finalizes, so a log without it is one whose recorder did not finish), and in lockstep the
    state stamps (k * ts from 0: a missing k is a lost state) and the commands (one per state
    but the last). Given the ``watch`` of a converged run, a log whose states do not converge
    at the tick the watcher saw (the rule of ``plot --convergence``) is named too.
    """
    from gradnmpc_ros.logs.mcap_io import LogError, LogReader, LOST_METADATA
    from gradnmpc_ros.logs.timeline import convergence_tick
    from gradnmpc_ros.ros.conversions import header_stamp_ns
    try:
        log = LogReader(path)
    except LogError as error:
        return [f'the log is not readable in full ({error})']
    records = [data for name, data in log.metadata if name == LOST_METADATA]
    found = [] if records else ['no lost_messages record (the recorder did not finish)']
    # commands the middleware dropped on the volatile cmd are in the log all the same when the
    # controller's latched history of them (controller/command) lost nothing
    history = next((t for t in log.channels if t.endswith('/controller/command')), None)
    kept = history is not None and not any(data.get(history, '0') != '0' for data in records)
    for data in records:
        found += [f'{topic}: {count} lost' + (f' (kept in {history})' if kept and
                                              topic.endswith(('/cmd', '/cmd_vel')) else '')
                  for topic, count in sorted(data.items()) if count != '0']
    states, commands = {}, 0
    for raw in log.raw_messages(['/state', '/cmd', '/cmd_vel']):
        if raw.topic != '/state':
            commands += 1
            continue
        stamp = header_stamp_ns(raw.data)
        if stamp is not None and stamp not in states:  # state 0 may be offered twice
            states[stamp] = raw
    if not states:
        return found + ['/state: no state']
    if lockstep:
        ticks = {int(round(stamp / (ts * 1e9))) for stamp in states}
        gaps = max(ticks) + 1 - len(ticks)
        if gaps:
            found.append(f'/state: {gaps} of {max(ticks) + 1} states missing')
        if commands < len(ticks) - 1:
            found.append(f'/cmd: {len(ticks) - 1 - commands} of {len(ticks) - 1} commands '
                         'missing')
    if watch is not None and not incomplete(found) and watch.convergence() is not None:
        positions = [log.decode(raw).position for _, raw in sorted(states.items())]
        errors = [float(np.linalg.norm(np.asarray(x, dtype=float) - watch.goal))
                  if len(x) == len(watch.goal) else math.inf for x in positions]
        logged, seen = convergence_tick(errors, watch.tolerance), watch.convergence()[0]
        if logged is None:
            found.append('the log does not show the convergence')
        elif logged != seen:
            found.append(f'the log converges at tick {logged}, the watcher saw tick {seen}')
    return found


def incomplete(lost):
    """Say whether the phrases of :func:`log_losses` name a loss not kept elsewhere in the log."""
    return any(not phrase.endswith('/controller/command)') for phrase in lost or ())
