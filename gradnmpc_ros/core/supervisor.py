"""
The tick's rules around Algorithm 1: act or hold, and what the controller says about it.

The controller node is an adapter (parameters, topics, timers, services); what a tick does is
decided here on plain numbers, with injected clocks (:class:`Clocks`), so every rule is tested
without DDS:

* :class:`Supervisor`: which hold applies and in what order, the command to send, the log
  lines (throttled per rule), enable/disable, plan resets and goal changes, the /diagnostics
  content (:meth:`Supervisor.health`);
* :class:`TickSchedule`: on simulated time, which arriving states and timer wakes tick;

beside :class:`~.delay.DelayWindow` (which commands sent before still act on the plant first)
and :class:`~.diagnostics.TickStatistics` (the counters behind /diagnostics).

A tick holds (publishes u_d) by the first rule that applies, in this order:

1. ``readers``: before its first act, while readers of the outputs are missing (the node's
   graph query, :class:`Supervisor`'s ``readers``);
2. the :class:`~.watchdog.StateWatchdog`'s rules: ``disabled``, ``malformed``, ``no_state``,
   ``stale`` (``state_timeout``);
3. ``step_failed``: Algorithm 1 raised (the plan is reset);

otherwise it acts on the latest state. Between ticks, ``clock``: a node clock that stood still
for ``clock_timeout`` wall seconds holds (only says so before the first tick); in lockstep a
state is not answered (``no_reader``) while nobody reads the command, nor before the readers of
rule 1, nor when it repeats the state answered last.
"""

from dataclasses import dataclass, replace
import math
import time
from typing import Callable, Optional

import numpy as np

from .delay import DelayWindow
from .diagnostics import diagnostic_values, ERROR, OK, TickStatistics, WARN
from .models import describe_error
from .watchdog import ClockMonitor, DivergenceMonitor, StateCheck, StateWatchdog, Throttle

__all__ = ['Clocks', 'HOLD_LOG_PERIOD', 'READER_WAIT', 'Supervisor', 'SUPERVISION_SETTINGS',
           'TickSchedule', 'Verdict']

HOLD_LOG_PERIOD = 5.0  # [s, wall] between repeated warnings for the same reason
READER_WAIT = 5.0  # [s, wall] longest wait for the discovered readers before the first act
#: The settings of the supervision that change at once (the controller's parameters of the name).
SUPERVISION_SETTINGS = ('state_timeout', 'sigma_min_warn', 'divergence_time', 'clock_timeout',
                        'delay_compensation', 'actuation_delay')


@dataclass
class Clocks:
    """
    The clocks the supervision reads, injected (a test passes its own).

    Parameters
    ----------
    now : callable
        ``now() -> float``: the node clock [s] (simulated time under ``use_sim_time``).
    wall : callable
        ``wall() -> float``: a steady wall clock [s] (throttling, the clock watch).
    stopwatch : callable
        ``stopwatch() -> float``: the clock a tick's whole time is measured on [s].
    simulated : callable
        ``simulated() -> bool``: whether ``now`` is simulated time (``use_sim_time``).

    """

    now: Callable[[], float]
    wall: Callable[[], float] = time.monotonic
    stopwatch: Callable[[], float] = time.perf_counter
    simulated: Callable[[], bool] = lambda: False


@dataclass(frozen=True)
class Verdict:
    """
    What a tick does: act (send ``command`` at ``sent``) or hold by ``rule``.

    Parameters
    ----------
    rule : str
        The rule that holds (``''`` when acting): the key warnings are throttled by.
    reason : str
        Why it holds, for the log and /diagnostics (``''`` when acting).
    command : ndarray or None
        The input to send: Algorithm 1's, u_d on a hold, None when nothing is sent (a stopped
        clock before the first tick is only said).
    sent : float or None
        The time of the command on the node clock [s]; None: now, when it goes out.
    state : ndarray or None
        The state the tick acts on.
    now : float or None
        The node-clock time of the tick's verdict [s].

    """

    rule: str = ''
    reason: str = ''
    command: Optional[np.ndarray] = None
    sent: Optional[float] = None
    state: Optional[np.ndarray] = None
    now: Optional[float] = None

    @property
    def acts(self):
        """Whether the tick runs Algorithm 1 (no rule holds)."""
        return not self.rule


class TickSchedule:
    """
    Ticks on simulated time: run on the states while they come, the timer otherwise.

    A tick runs when a state arrives whose time (the later of its stamp and its receipt on the
    node clock) has reached the next tick time, ts after the time of the state ticked last
    (within half a period; the first state at once). Against the lockstep simulator, which
    publishes /clock k ts and then state k, each state is thus answered once with the command
    computed from it, whichever of the two messages is taken first, and as fast as the pair
    can go: a timer on simulated time only wakes on the wall clock. The timer still ticks when
    no state has ticked for one and a half periods of simulated time (the watchdog then holds
    on a stale state).

    Parameters
    ----------
    ts : float
        The sampling period [s].

    """

    def __init__(self, ts):
        self.ts = float(ts)
        self._next_due = -math.inf        # the time base of the next state tick
        self._last_tick = -math.inf       # node-clock time of the last tick

    def timer_due(self, now):
        """Return whether the timer's wake at ``now`` [s] ticks (no state ticked lately)."""
        if now - self._last_tick >= 1.5 * self.ts:
            self._last_tick = now
            return True
        return False

    def state_due(self, state_time, now):
        """Return whether a state of time ``state_time`` [s], taken at ``now`` [s], ticks."""
        if state_time >= self._next_due - 0.5 * self.ts:
            self._next_due = state_time + self.ts
            # from the state's time: one taken before its /clock must not leave the timer due
            # at the next /clock, before the next state arrives (it would tick on this one again)
            self._last_tick = max(state_time, now)
            return True
        return False


class Supervisor:
    """
    The rules of the controller's ticks around one pass of Algorithm 1.

    A tick is :meth:`begin_tick`, :meth:`decide`, :meth:`step` when it acts, the command sent,
    :meth:`announce`, and :meth:`end_tick` after the per-tick outputs when it acted. The hold
    order is in the module docstring.

    Parameters
    ----------
    controller : GradientNMPC
        Algorithm 1 (its ``model`` gives u_d and the state checks).
    clocks : Clocks
        The node, wall and stopwatch clocks.
    logger : object
        Has ``info(text)`` and ``warning(text)`` (an rclpy or a ``logging`` logger).
    ts : float
        The sampling period [s] (an overrun is a tick longer than ts).
    readers : callable, optional
        ``readers() -> (required, discovered)``: the readers of the outputs the first act
        still waits for, each a text or None: ``required`` ones (``wait_for_readers``) are
        waited for as long as it takes, ``discovered`` ones ``READER_WAIT`` s at most; asked
        until the first act.
    lockstep : bool
        Ticks answer states (``tick_on_state``).
    magnitude : float
        A state with a component beyond +-magnitude is malformed (:class:`StateCheck`).
    state_timeout, sigma_min_warn, divergence_time, clock_timeout : float
        The controller's parameters of these names (0 disables each).
    delay_compensation : bool
        Plan a timer tick from the state its command will act on (:class:`DelayWindow`).
    actuation_delay : float
        From sending a command to the plant using it [s].

    """

    def __init__(self, controller, clocks, logger, ts, readers=None, lockstep=False,
                 magnitude=math.inf, **settings):
        self.controller = controller
        self.model = controller.model
        self.u_d = np.asarray(self.model.equilibrium_input, dtype=float)
        self.ts = float(ts)
        self.stats = TickStatistics()
        self.watchdog = StateWatchdog(StateCheck(self.model, magnitude))
        self.divergence = DivergenceMonitor(0.0)
        self.clock_monitor = ClockMonitor(0.0)
        self.clock_stopped = 0.0          # wall seconds the node clock has stood still
        self.delay = DelayWindow(self.u_d, ts, clocks.simulated, lockstep)
        self.schedule = TickSchedule(ts)
        self.sigma_min_warn = 0.0
        self.lockstep = bool(lockstep)
        self._clocks = clocks
        self._logger = logger
        self._readers = readers or (lambda: (None, None))
        self._reader_wait_since = None    # when a discovered reader was first waited for
        self._throttle = Throttle(HOLD_LOG_PERIOD)
        self._hold_reason = None          # (rule, text) of the hold in force, None when acting
        self._acting = False              # the outputs had their readers once: act from now
        self._answered_key = None         # lockstep: the state answered last
        self._started = None              # the stopwatch at the start of the tick
        self._diagnostics_wall = -math.inf  # when the clock watch last published /diagnostics
        self._state_stamp = None          # the latest good state's stamp [s]
        for name, value in settings.items():
            self.apply(name, value)

    def apply(self, name, value):
        """Apply the setting ``name`` (one of ``SUPERVISION_SETTINGS``) from the next use on."""
        if name == 'state_timeout':
            self.watchdog.timeout = value
        elif name == 'sigma_min_warn':
            self.sigma_min_warn = float(value)
        elif name == 'divergence_time':
            self.divergence.window = value
        elif name == 'clock_timeout':
            self.clock_monitor.timeout = value
        elif name == 'delay_compensation':
            self.delay.compensation = bool(value)
        elif name == 'actuation_delay':
            self.delay.actuation_delay = float(value)
        else:
            raise KeyError(f'{name!r} is not a setting of the supervision')

    def restart(self, controller):
        """Take a fresh controller (``~/reset``): the state error is watched anew."""
        self.controller = controller
        self.divergence.clear()

    def configure(self, settings):
        """Hand changed settings to the controller; a new goal restarts the divergence watch."""
        if 'goal' in settings:
            self.divergence.clear()      # the state error jumps with the goal, by design
        self.controller.configure(**settings)

    def enable(self, enabled):
        """Enable (act) or disable (hold u_d) the controller; return the line said."""
        self.watchdog.enabled = bool(enabled)
        self.divergence.clear()
        message = 'enabled' if enabled else 'disabled: publishing u_d'
        self._logger.info(message)
        return message

    # -- states --------------------------------------------------------------------------------

    def offer(self, x, stamp_ns):
        """Take a state stamped ``stamp_ns`` [ns]; return whether it was good (else dropped)."""
        now = self._clocks.now()
        if self.watchdog.offer(x, now) is not None:
            return False
        self.delay.measured(stamp_ns, now)
        self._state_stamp = stamp_ns * 1e-9
        return True

    def state_time(self):
        """
        Return the time of the latest good state [s]: the clock a reference is followed on.

        In lockstep its stamp (the simulator's time, whatever the node clock); otherwise when
        the plant measured it on the node clock (:meth:`DelayWindow.measured`: the stamp when
        plausible, else its receipt). None before the first state.
        """
        if self.lockstep and self._state_stamp is not None:
            return self._state_stamp
        return self.delay.measured_at

    def reject(self, problem):
        """Drop a state message that could not even be read: hold until a good one."""
        self.watchdog.reject(problem)

    def answers(self, stamp_ns, values, command_readers):
        """
        Lockstep: return whether to answer this state (its stamp [ns] and raw values).

        A state is not answered while nobody subscribes to the command (``command_readers``
        0: the answer would be lost and the plan advanced for nothing; the lockstep simulator
        re-publishes state 0 until its first command arrives), nor when it repeats the state
        answered last (same stamp and values): its command is already on its way, and
        stepping again would advance the plan twice for one plant step. The first state is
        also left unanswered while ``readers`` waits (a recorder that matched late would miss
        the first ticks).
        """
        if command_readers == 0:
            self.say('no_reader', 'waiting for a subscriber on the command topic before '
                     'answering')
            return False
        waiting = None if self._acting else self._waiting()
        if waiting is not None:
            self.say('readers', f'{waiting} before the first answer')
            return False
        key = (stamp_ns, tuple(values))
        if key == self._answered_key:
            return False
        self._answered_key = key
        return True

    def _waiting(self):
        """Return what the first act waits for, None when it may act (given up, said once)."""
        required, discovered = self._readers()
        if required is not None or discovered is None:
            return required
        wall = self._clocks.wall()
        if self._reader_wait_since is None:
            self._reader_wait_since = wall
        if wall - self._reader_wait_since < READER_WAIT:
            return discovered
        if self._reader_wait_since > -math.inf:
            self._reader_wait_since = -math.inf  # said once
            self._logger.warning(f'{discovered}: given up after {READER_WAIT:g} s, '
                                 'acting without it')
        return None

    def timer_ticks(self):
        """Return whether a timer wake ticks: always on wall time, by the schedule on sim time."""
        return not self._clocks.simulated() or self.schedule.timer_due(self._clocks.now())

    def state_ticks(self, stamp_ns):
        """Return whether the state just taken (stamped ``stamp_ns`` [ns]) ticks now."""
        if self.lockstep:
            return True
        if not self._clocks.simulated():
            return False
        now = self._clocks.now()
        return self.schedule.state_due(max(stamp_ns * 1e-9, now), now)

    # -- the tick ------------------------------------------------------------------------------

    def begin_tick(self):
        """Start the stopwatch of a tick (its whole time is what must fit in ts)."""
        self._started = self._clocks.stopwatch()

    def decide(self):
        """Return the tick's :class:`Verdict` by the first rule that holds, or to act."""
        if not self._acting:
            waiting = self._waiting()
            if waiting is not None:
                return Verdict('readers', f'{waiting} before acting', self.u_d)
            self._acting = True
        now = self._clocks.now()
        state, reason = self.watchdog.decide(now)
        if state is None:
            return Verdict(self.watchdog.held_by, reason, self.u_d, now=now)
        return Verdict(sent=self.delay.send_time(now), state=state, now=now)

    def step(self, verdict, pending=None, t=None):
        """
        Run Algorithm 1 on the verdict's state; return it with the command (or a hold).

        ``pending``: the inputs the plant applies first (:meth:`pending_inputs`); ``t``: the
        state's time on the reference's clock while tracking (``GradientNMPC.step``). The model
        may be user code: any failure holds u_d, and a plan that made the step fail is not kept.
        """
        try:
            u = (self.controller.step(verdict.state, pending) if t is None else
                 self.controller.step(verdict.state, pending, t))
        except Exception as error:
            reason = (f'the controller step failed (model {self.model.name!r}): '
                      f'{describe_error(error)}; the plan is reset')
            self.controller.reset()
            self.stats.fail(reason)
            return Verdict('step_failed', reason, self.u_d, now=verdict.now)
        return replace(verdict, command=u)

    def pending_inputs(self, sent):
        """List the commands already sent that act before a command sent at ``sent`` [s]."""
        recent = self.stats.recent_times
        return self.delay.pending(sent, recent[-1] if recent else None)

    def record(self, u, sent=None):
        """Note the command ``u`` sent at ``sent`` [s] (None: now) for the delay window."""
        self.delay.history.record(self._clocks.now() if sent is None else sent, u)

    def announce(self, verdict):
        """
        Say the verdict once its command went out: count and warn a hold, or acting again.

        A hold's warning comes at once when its rule changes, then every ``HOLD_LOG_PERIOD``
        s; a verdict without a command (a stopped clock before any tick) is only said.
        """
        if verdict.acts:
            if self._hold_reason is not None:
                self._logger.info(f'acting again after: {self._hold_reason[1]}')
                self._hold_reason = None
        elif verdict.command is None:
            self.say(verdict.rule, verdict.reason)
        else:
            self.stats.held += 1
            self.say(verdict.rule, f'publishing u_d: {verdict.reason}')

    def say(self, rule, text):
        """Warn ``text`` at once when the ``rule`` in force changes, then throttled by rule."""
        changed = self._hold_reason is None or self._hold_reason[0] != rule
        if self._throttle.ready(rule, self._clocks.wall(), changed):
            self._logger.warning(text)
        self._hold_reason = (rule, text)

    def end_tick(self, verdict):
        """Count an acting tick, after its outputs: statistics, re-seed note, divergence."""
        last = self.controller.last
        if last.reseeded and self._throttle.ready('reseeded', self._clocks.wall()):
            self._logger.info(
                f're-seeded the plan ({last.reseeded}): state error '
                f'{last.state_error:.3g}, a fresh random sequence (reseed: auto)')
        tick_time = self._clocks.stopwatch() - self._started
        self.stats.add(last, tick_time, self.ts, verdict.command)
        reference = getattr(self.controller, 'reference', None)
        if reference is None or last.reference_time >= reference.end_time:
            # a set-point's error (or a reference's last point): along a path, the tracking
            # error rises and falls with the curvature (0.001 to 2.5 mm on the figure-8), no
            # divergence
            self.divergence.add(verdict.now, last.state_error)

    # -- the clock watch -----------------------------------------------------------------------

    def watch_clock(self, node_ns):
        """
        Look at the node clock (``node_ns`` [ns]) on the wall clock; a hold if it stopped.

        Returns None while it runs; a stopped clock holds u_d once the node ticked (the clock
        was lost), before that it is only said (a :class:`Verdict` without a command).
        """
        self.clock_stopped = self.clock_monitor.stopped_for(node_ns, self._clocks.wall())
        if not self.clock_stopped:
            return None
        reason = (f'the node clock has stood at {node_ns * 1e-9:.3f} s for '
                  f'{self.clock_stopped:.1f} s of wall time (clock_timeout '
                  f'{self.clock_monitor.timeout:g} s; use_sim_time '
                  f'{str(self._clocks.simulated()).lower()}: is /clock published?)')
        command = self.u_d if self.stats.ticks or self.stats.held else None
        return Verdict('clock', reason, command)

    def diagnostics_due(self, period):
        """Return whether the clock watch publishes /diagnostics now (the node timer is dead)."""
        wall = self._clocks.wall()
        if period <= 0.0 or wall - self._diagnostics_wall < period:
            return False
        self._diagnostics_wall = wall
        return True

    # -- diagnostics ---------------------------------------------------------------------------

    def health(self):
        """
        Aggregate status: (level, message, key-values) for /diagnostics.

        ERROR while the watchdog holds for a state reason (missing, stale, malformed), while
        the steps fail (every tick of the last window failed; WARN if some did), while the node
        clock stands still (``clock_timeout``) and when the state error grew ten-fold over
        ``divergence_time``; WARN when disabled, when the state error grew two-fold over
        ``divergence_time``, when sigma_min(D_k) fell below ``sigma_min_warn`` or a tick
        overran ts in the last window; OK otherwise. The values are
        :func:`~.diagnostics.diagnostic_values`.
        """
        stats = self.stats
        now = self._clocks.now()
        state, reason = self.watchdog.decide(now)
        warnings = []
        level = OK
        if state is None and not self.watchdog.enabled:
            level = WARN
            warnings.append('disabled: publishing u_d')
        elif state is None:
            level = ERROR
            warnings.append(f'publishing u_d: {reason}')
        if self.clock_stopped:
            level = ERROR
            warnings.append(f'node clock stopped for {self.clock_stopped:.1f} s (wall): '
                            'publishing u_d')
        if stats.window_failed or stats.failure:
            every = stats.failure is not None and not stats.window_times
            level = max(level, ERROR if every else WARN)
            text = f'{stats.window_failed} step(s) failed' + (', none succeeded' if every else '')
            warnings.append(text + (f'; last: {stats.failure}' if stats.failure else ''))
        growth = self.divergence.growth(now) if state is not None else None
        if growth is not None:
            ratio, first, last = growth
            error = ratio >= DivergenceMonitor.ERROR_GROWTH
            level = max(level, ERROR if error else WARN)
            text = (f'diverging: the state error grew from {first:.3g} to {last:.3g} over '
                    f'{self.divergence.window:g} s (divergence_time)')
            warnings.append(text)
            if self._throttle.ready('diverging', self._clocks.wall()):
                self._logger.warning(text)
        if self.sigma_min_warn > 0.0 and stats.window_sigma < self.sigma_min_warn:
            level = max(level, WARN)
            warnings.append(f'D_k near-singular: sigma_min {stats.window_sigma:.3g} < '
                            f'{self.sigma_min_warn:g}')
        if stats.window_overruns:
            level = max(level, WARN)
            warnings.append(f'{stats.window_overruns} tick(s) overran the period {self.ts:g} s')
        last = stats.last
        if not warnings:
            warnings.append('controlling' if last is None else
                            f'controlling: predicted error {last.predicted_error:.3g}')
        if stats.window_reseeds:          # a note, not a fault (the remark after Theorem 1)
            warnings.append(f're-seeded the plan {stats.window_reseeds} time(s): '
                            f'{stats.last_reseed}')
        values = diagnostic_values(stats, self.controller, self.watchdog.age(now),
                                   self.watchdog.enabled)
        return level, '; '.join(warnings), values

    def report(self):
        """Return :meth:`health` for a /diagnostics message and start a new statistics window."""
        health = self.health()
        self.stats.new_window()
        return health
