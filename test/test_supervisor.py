"""The tick's supervision on injected clocks: holds and their order, monitors, logs, statistics."""

import math

from gradnmpc_ros import get_model, GradientNMPC
from gradnmpc_ros.core import kernels
from gradnmpc_ros.core.delay import DelayWindow
from gradnmpc_ros.core.diagnostics import (diagnostic_text, ERROR, OK, RECENT_TICKS,
                                           TickStatistics, WARN)
from gradnmpc_ros.core.nmpc import TickDiagnostics
from gradnmpc_ros.core.supervisor import (Clocks, HOLD_LOG_PERIOD, READER_WAIT,
                                          SUPERVISION_SETTINGS, Supervisor, TickSchedule,
                                          Verdict)
import numpy as np
import pytest

UNICYCLE = get_model('unicycle')
TS = 0.01
X = np.array([1.0, 2.0, 0.5])
U = np.array([3.0, -4.0])


def diagnostics(**values):
    """Return a TickDiagnostics of a plain tick, with ``values`` replaced."""
    plain = {'predicted_error_before': 0.5, 'predicted_error': 0.25, 'state_error': 2.0,
             'step_size': 1.0, 'halvings': 3, 'sigma_min': 0.5, 'open_loop': False,
             'skipped': False, 'compute_time': 1e-3, 'reseeded': '', 'delay_steps': 0}
    return TickDiagnostics(**{**plain, **values})


class StubController:
    """Algorithm 1 stand-in: returns ``command`` with ``last`` = ``tick`` (or raises)."""

    def __init__(self, command=U, tick=None, error=None):
        self.model = UNICYCLE
        self.horizon = 10
        self.backend = 'numpy'
        self.command, self.tick, self.error = np.asarray(command, dtype=float), tick, error
        self.steps, self.resets, self.configured = [], 0, []
        self.last = None

    def step(self, x, pending=None):
        self.steps.append((np.array(x), pending))
        if self.error is not None:
            raise self.error
        self.last = self.tick or diagnostics()
        return self.command

    def reset(self):
        self.resets += 1

    def configure(self, **settings):
        self.configured.append(settings)


class Logger:
    """Keep what is said, as (level, text)."""

    def __init__(self):
        self.lines = []

    def info(self, text):
        self.lines.append(('info', text))

    def warning(self, text):
        self.lines.append(('warning', text))

    def said(self, level='warning'):
        return [text for lv, text in self.lines if lv == level]


class FakeClocks:
    """Node, wall and stopwatch clocks set by the test; ``simulated`` is use_sim_time."""

    def __init__(self, simulated=False):
        self.now, self.wall, self.stopwatch, self.simulated = 100.0, 5000.0, 0.0, simulated

    def clocks(self):
        return Clocks(now=lambda: self.now, wall=lambda: self.wall,
                      stopwatch=lambda: self.stopwatch, simulated=lambda: self.simulated)


def make(controller=None, readers=None, simulated=False, lockstep=False, ts=TS, **settings):
    """Return (supervisor, clocks, logger) on fake clocks."""
    clocks, logger = FakeClocks(simulated), Logger()
    supervisor = Supervisor(controller or StubController(), clocks.clocks(), logger, ts,
                            readers=readers, lockstep=lockstep, magnitude=1e9, **settings)
    return supervisor, clocks, logger


def tick(supervisor, clocks=None, took=0.0):
    """Run one tick as the node does (the command sent, no outputs); return its verdict."""
    supervisor.begin_tick()
    verdict = supervisor.decide()
    if verdict.acts:
        verdict = supervisor.step(verdict, supervisor.pending_inputs(verdict.sent))
    if verdict.command is not None:
        supervisor.record(verdict.command, verdict.sent)
    supervisor.announce(verdict)
    if verdict.acts:
        if clocks is not None:
            clocks.stopwatch += took
        supervisor.end_tick(verdict)
    return verdict


# -- the holds and their order ----------------------------------------------------------------

def test_the_readers_hold_before_every_watchdog_rule_and_are_asked_until_the_first_act():
    asked, waiting = [], ['waiting for 1 subscriber(s) on every output topic (wait_for_readers)']
    supervisor, clocks, _ = make(readers=lambda: asked.append(1) or (waiting[0], None))
    supervisor.enable(False)                 # disabled and no state: the readers still first
    verdict = supervisor.decide()
    assert (verdict.rule, verdict.reason) == ('readers', f'{waiting[0]} before acting')
    np.testing.assert_array_equal(verdict.command, UNICYCLE.equilibrium_input)
    waiting[0] = None
    assert supervisor.decide().rule == 'disabled'
    supervisor.decide()
    assert len(asked) == 2                   # acting once: the readers are not asked again


def test_discovered_readers_are_waited_for_a_while_then_given_up_once():
    text = 'waiting for the 2 subscriber(s) of /cmd to match'
    supervisor, clocks, logger = make(readers=lambda: (None, text))
    assert supervisor.decide().reason == f'{text} before acting'
    clocks.wall += READER_WAIT / 2
    assert not supervisor.answers(1, (0.0,), command_readers=1)
    assert logger.said() == [f'{text} before the first answer']
    clocks.wall += READER_WAIT / 2
    assert supervisor.answers(1, (0.0,), 1) and supervisor.answers(2, (0.0,), 1)
    assert supervisor.decide().rule == 'no_state'
    assert logger.said()[1:] == [f'{text}: given up after 5 s, acting without it']


def test_required_readers_are_waited_for_as_long_as_it_takes():
    text = 'waiting for 1 subscriber(s) on every output topic (wait_for_readers)'
    supervisor, clocks, _ = make(readers=lambda: (text, 'waiting for the 2 subscriber(s)'))
    clocks.wall += 1000 * READER_WAIT
    assert supervisor.decide().reason == f'{text} before acting'


@pytest.mark.parametrize('setup,rule,reason', [
    (lambda s, c: None, 'no_state', 'no state received yet'),
    (lambda s, c: s.enable(False), 'disabled', 'disabled through ~/enable'),
    (lambda s, c: s.offer([np.nan, 0.0, 0.0], 0), 'malformed',
     'dropped a malformed state: state is not finite in x: [nan, 0.0, 0.0]'),
    (lambda s, c: s.offer([2e9, 0.0, 0.0], 0), 'malformed',
     'dropped a malformed state: state [2.e+09 0.e+00 0.e+00] has a component beyond +-1e+09'),
    (lambda s, c: s.reject('state: cannot read the message'), 'malformed',
     'dropped a malformed state: state: cannot read the message'),
    (lambda s, c: (s.offer(X, 0), setattr(c, 'now', c.now + 0.75)), 'stale',
     'state is stale: last received 0.750 s ago (state_timeout 0.5 s)'),
])
def test_each_watchdog_rule_holds_u_d_with_its_reason(setup, rule, reason):
    supervisor, clocks, _ = make(state_timeout=0.5)
    setup(supervisor, clocks)
    verdict = supervisor.decide()
    assert (verdict.rule, verdict.reason, verdict.acts) == (rule, reason, False)
    np.testing.assert_array_equal(verdict.command, UNICYCLE.equilibrium_input)


def test_a_state_outside_the_model_domain_is_malformed():
    class Bounded(type(UNICYCLE)):

        def in_domain(self, x):
            return x[0] < 10.0
    controller = StubController()
    controller.model = Bounded()
    supervisor, _, _ = make(controller)
    assert supervisor.offer([1.0, 0.0, 0.0], 0) and not supervisor.offer([20.0, 0.0, 0.0], 0)
    assert supervisor.decide().reason.endswith("is outside the domain of model 'unicycle'")


def test_disabled_comes_before_a_malformed_state_and_enable_acts_again():
    supervisor, _, logger = make()
    supervisor.offer([np.nan, 0.0, 0.0], 0)
    assert supervisor.enable(False) == 'disabled: publishing u_d'
    assert supervisor.decide().rule == 'disabled'
    assert supervisor.enable(True) == 'enabled'
    assert supervisor.decide().rule == 'malformed'
    supervisor.offer(X, 0)
    assert supervisor.decide().acts
    assert logger.said('info') == ['disabled: publishing u_d', 'enabled']


def test_a_fresh_state_acts_and_a_failed_step_holds_and_resets_the_plan():
    supervisor, _, _ = make()
    supervisor.offer(X, 0)
    verdict = tick(supervisor)
    assert verdict.acts and verdict.rule == '' and verdict.now == 100.0
    np.testing.assert_array_equal(verdict.command, U)
    np.testing.assert_array_equal(supervisor.controller.steps[0][0], X)
    failing = StubController(error=ZeroDivisionError('float division by zero'))
    supervisor.restart(failing)
    verdict = tick(supervisor)
    assert verdict.rule == 'step_failed' and failing.resets == 1
    assert verdict.reason == ("the controller step failed (model 'unicycle'): ZeroDivisionError: "
                              'float division by zero; the plan is reset')
    assert (supervisor.stats.failed, supervisor.stats.failure) == (1, verdict.reason)
    np.testing.assert_array_equal(verdict.command, UNICYCLE.equilibrium_input)


def test_the_command_is_the_cores_and_the_diagnostics_name_its_backend():
    controller = GradientNMPC(UNICYCLE, 10, initial_sequence='random', seed=0)
    supervisor, _, _ = make(controller)
    supervisor.offer(X, 0)
    verdict = tick(supervisor)
    core = GradientNMPC(UNICYCLE, 10, initial_sequence='random', seed=0)
    np.testing.assert_array_equal(verdict.command, core.step(X))
    values = supervisor.health()[2]
    assert values['backend'] == kernels.backend_label(controller.backend, UNICYCLE)
    assert values['predicted error'] == core.last.predicted_error


# -- what is said ------------------------------------------------------------------------------

def test_a_hold_is_said_at_once_then_once_per_period_of_its_rule_and_acting_again_once():
    supervisor, clocks, logger = make(state_timeout=0.5)
    tick(supervisor)
    tick(supervisor)                          # the same rule: not said again
    assert logger.said() == ['publishing u_d: no state received yet']
    assert supervisor.stats.held == 2
    clocks.wall += HOLD_LOG_PERIOD
    tick(supervisor)
    assert logger.said() == ['publishing u_d: no state received yet'] * 2
    supervisor.offer(X, 0)
    clocks.now += 0.6
    clocks.wall += 0.1
    tick(supervisor)                          # another rule: said at once
    stale = 'publishing u_d: state is stale: last received 0.600 s ago (state_timeout 0.5 s)'
    assert logger.said()[-1] == stale
    clocks.now += 0.1
    tick(supervisor)                          # stale again, another age: the rule decides
    assert len(logger.said()) == 3
    supervisor.offer(X, 0)
    tick(supervisor)
    tick(supervisor)
    assert logger.said('info') == ['acting again after: publishing u_d: state is stale: last '
                                   'received 0.700 s ago (state_timeout 0.5 s)']
    clocks.now += 0.6                         # stale again at once: said at once
    tick(supervisor)
    assert logger.said()[-1] == stale and len(logger.said()) == 4


def test_a_verdict_without_a_command_is_only_said():
    supervisor, _, logger = make()
    supervisor.announce(Verdict('clock', 'the node clock has stood'))
    assert logger.said() == ['the node clock has stood'] and supervisor.stats.held == 0


def test_lockstep_answers_each_new_state_once_and_only_with_its_readers():
    waiting = ['waiting for 1 subscriber(s) on every output topic (wait_for_readers)']
    supervisor, _, logger = make(readers=lambda: (waiting[0], None), lockstep=True)
    assert not supervisor.answers(5, (1.0, 2.0), command_readers=0)
    assert logger.said() == ['waiting for a subscriber on the command topic before answering']
    assert not supervisor.answers(5, (1.0, 2.0), command_readers=1)
    assert logger.said()[-1] == f'{waiting[0]} before the first answer'
    waiting[0] = None
    assert supervisor.answers(5, (1.0, 2.0), 1)
    assert not supervisor.answers(5, (1.0, 2.0), 1)       # the same state again
    assert supervisor.answers(5, (1.0, 2.5), 1) and supervisor.answers(6, (1.0, 2.5), 1)
    assert supervisor.state_ticks(6)


def test_the_re_seed_note_is_said_once_per_period():
    supervisor, clocks, logger = make(StubController(tick=diagnostics(reseeded='stall')))
    supervisor.offer(X, 0)
    for _ in range(3):
        tick(supervisor)
    assert logger.said('info') == ['re-seeded the plan (stall): state error 2, a fresh random '
                                   'sequence (reseed: auto)']
    clocks.wall += HOLD_LOG_PERIOD
    tick(supervisor)
    assert len(logger.said('info')) == 2 and supervisor.stats.reseeds == 4


# -- the clock watch ---------------------------------------------------------------------------

def test_a_stopped_node_clock_is_said_before_the_first_tick_and_held_after():
    supervisor, clocks, _ = make(clock_timeout=1.0, simulated=True)
    assert supervisor.watch_clock(12_000_000_000) is None
    clocks.wall += 0.5
    assert supervisor.watch_clock(12_000_000_000) is None and supervisor.clock_stopped == 0.0
    clocks.wall += 0.5
    verdict = supervisor.watch_clock(12_000_000_000)
    assert verdict.rule == 'clock' and verdict.command is None and not verdict.acts
    assert verdict.reason == ('the node clock has stood at 12.000 s for 1.0 s of wall time '
                              '(clock_timeout 1 s; use_sim_time true: is /clock published?)')
    tick(supervisor)                          # a hold counts as having ticked
    verdict = supervisor.watch_clock(12_000_000_000)
    np.testing.assert_array_equal(verdict.command, UNICYCLE.equilibrium_input)
    assert supervisor.watch_clock(12_000_000_001) is None and supervisor.clock_stopped == 0.0


def test_the_clock_watch_publishes_diagnostics_once_per_period_and_never_with_zero():
    supervisor, clocks, _ = make()
    assert not supervisor.diagnostics_due(0.0)
    assert supervisor.diagnostics_due(1.0) and not supervisor.diagnostics_due(1.0)
    clocks.wall += 0.5
    assert not supervisor.diagnostics_due(1.0)
    clocks.wall += 0.5
    assert supervisor.diagnostics_due(1.0)


# -- when a tick runs --------------------------------------------------------------------------

def test_on_wall_time_the_timer_ticks_and_the_states_do_not():
    supervisor, _, _ = make()
    assert all(supervisor.timer_ticks() for _ in range(3))
    assert not supervisor.state_ticks(0)


def test_lockstep_ticks_on_every_state():
    supervisor, _, _ = make(lockstep=True, simulated=True)
    assert supervisor.state_ticks(0) and supervisor.state_ticks(0)


def test_on_simulated_time_the_states_tick_and_the_timer_stands_in_when_they_stop():
    supervisor, clocks, _ = make(simulated=True)
    assert supervisor.state_ticks(int(100.0e9))          # the first state at once
    assert not supervisor.timer_ticks()                  # a state ticked just now
    clocks.now = 100.004
    assert not supervisor.state_ticks(100_004_000_000)   # before ts - ts/2 after the last
    clocks.now = 100.006
    assert supervisor.state_ticks(100_006_000_000)       # within half a period of the next
    clocks.now = 100.006 + 1.4 * TS
    assert not supervisor.timer_ticks()
    clocks.now = 100.006 + 1.6 * TS                      # no state for 1.5 ts: the timer
    assert supervisor.timer_ticks() and not supervisor.timer_ticks()
    clocks.now = 100.2                                   # a state taken later than its stamp
    assert supervisor.state_ticks(100_100_000_000)       # ticks as of 100.2: next at 100.21
    clocks.now = 100.204
    assert not supervisor.state_ticks(100_204_000_000)
    clocks.now = 100.206
    assert supervisor.state_ticks(100_206_000_000)


def test_a_state_before_its_clock_is_not_ticked_again_by_the_timer_at_the_next_clock():
    # the lockstep simulator sends /clock k ts and state k; taken in the order state k,
    # then (after the command) /clock (k + 1) ts before state k + 1, the timer's wake must not
    # tick on state k again: one period has passed since its time, not 1.5 since its arrival
    supervisor, clocks, _ = make(simulated=True)
    clocks.now = 5.86
    assert supervisor.state_ticks(5_870_000_000)          # state 587 before /clock 5.87
    clocks.now = 5.88                                     # /clock 5.88 before state 588
    assert not supervisor.timer_ticks()
    assert supervisor.state_ticks(5_880_000_000)


def test_the_schedule_starts_by_ticking():
    schedule = TickSchedule(TS)
    assert schedule.timer_due(-1e9) and schedule.state_due(-1e9, -1e9)


# -- the delay window --------------------------------------------------------------------------

def test_the_stamp_is_when_the_plant_measured_unless_implausible():
    window = DelayWindow([0.0, 0.0], TS, simulated=lambda: False)
    for stamp, kept in [(99.5, 99.5), (98.9, 100.0), (100.0005, 100.0005), (100.002, 100.0)]:
        window.measured(int(round(stamp * 1e9)), now=100.0)
        assert window.measured_at == pytest.approx(kept, abs=1e-9), stamp
    assert window.send_time(99.0) == 99.0                # wall time: the command is sent now
    sim = DelayWindow([0.0, 0.0], TS, simulated=lambda: True)
    sim.measured(100_010_500_000, now=100.0)             # up to a tick ahead on sim time
    assert sim.measured_at == pytest.approx(100.0105, abs=1e-9)
    assert sim.send_time(100.0) == sim.measured_at and sim.send_time(100.02) == 100.02
    sim.measured(100_011_500_000, now=100.0)
    assert sim.measured_at == 100.0


def test_nothing_is_pending_in_lockstep_without_compensation_or_before_a_state():
    for window in (DelayWindow([0.0], TS, lambda: False, lockstep=True, compensation=True),
                   DelayWindow([0.0], TS, lambda: False, compensation=False)):
        window.measured(int(100e9), 100.0)
        assert window.pending(100.05, 0.0) is None
    assert DelayWindow([0.0], TS, lambda: False, compensation=True).pending(1.0) is None


def test_the_last_ticks_time_and_the_actuation_delay_widen_the_window_on_wall_time():
    window = DelayWindow([0.0], TS, lambda: False, compensation=True, actuation_delay=0.004)
    window.history.record(99.995, [7.0])
    window.measured(100_020_000_000, 100.022)
    # the command acts at 100.026: in time for the plant step of 100.030
    assert window.pending(100.022, 0.0).shape == (0, 1)
    # at 100.041 (15 ms of the last tick, 4 of actuation): after the steps of .030 and .040
    np.testing.assert_array_equal(window.pending(100.022, 0.015), [[7.0], [7.0]])
    window.actuation_delay = 0.0
    np.testing.assert_array_equal(window.pending(100.022, 0.015), [[7.0]])  # at 100.037
    sim = DelayWindow([0.0], TS, lambda: True, compensation=True, actuation_delay=0.004)
    sim.history.record(99.995, [7.0])
    sim.measured(100_020_000_000, 100.022)
    assert sim.pending(100.022, 0.015).shape == (0, 1)   # sim time: wall compute is not time


def test_the_supervisor_counts_the_whole_last_tick_in_the_delay_window():
    # ts 20 ms: state 0 stamped 100.000 s, ticked at 100.002 s (15 ms); state 1 stamped 100.020
    # s, ticked at 100.022 s: its command acts at 100.041 s, after the step of 100.040 s
    supervisor, clocks, _ = make(ts=0.02, delay_compensation=True, actuation_delay=0.004)
    clocks.now = 100.002
    supervisor.offer(X, 100_000_000_000)
    tick(supervisor, clocks, took=0.015)
    assert supervisor.controller.steps[0][1].shape == (0, 2)
    clocks.now = 100.022
    supervisor.offer(X, 100_020_000_000)
    tick(supervisor, clocks)
    np.testing.assert_array_equal(supervisor.controller.steps[1][1], [U])
    assert list(supervisor.stats.recent_times) == [0.015, 0.0]


# -- the divergence monitor --------------------------------------------------------------------

def grow(supervisor, clocks, errors, controller):
    """Tick once per 0.1 s with the state errors ``errors``."""
    for error in errors:
        controller.tick = diagnostics(state_error=error)
        supervisor.offer(X, 0)
        tick(supervisor)
        clocks.now += 0.1


@pytest.mark.parametrize('factor,level', [(4.0, WARN), (100.0, ERROR)])
def test_a_growing_state_error_warns_or_errors_once_per_period(factor, level):
    controller = StubController()
    supervisor, clocks, logger = make(controller, divergence_time=2.0)
    grow(supervisor, clocks, np.geomspace(1.0, factor, 21), controller)
    got, message, _ = supervisor.health()
    assert got == level and message.startswith('diverging: the state error grew from ')
    assert message.endswith(' over 2 s (divergence_time)')
    supervisor.health()
    assert logger.said() == [message]


@pytest.mark.parametrize('change', [
    lambda s: s.configure({'goal': [1.0, 0.0, 0.0]}),
    lambda s: s.restart(s.controller),
    lambda s: s.enable(True),
])
def test_a_new_goal_a_reset_or_enable_restart_the_divergence_watch(change):
    controller = StubController()
    supervisor, clocks, _ = make(controller, divergence_time=2.0)
    grow(supervisor, clocks, np.geomspace(1.0, 100.0, 21), controller)
    change(supervisor)
    grow(supervisor, clocks, [12.0], controller)
    assert supervisor.health()[0] == OK


def test_the_divergence_watch_skips_the_error_along_a_reference_and_watches_its_last_point():
    # along a path the tracking error rises and falls with the curvature (a thousandfold on
    # the figure-8), which is no divergence; past the reference's end it is a set-point's
    from gradnmpc_ros.core.reference import Reference
    controller = StubController()
    controller.reference = Reference(UNICYCLE, [0.0, 10.0], [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    supervisor, clocks, _ = make(controller, divergence_time=2.0)
    for error in np.geomspace(1e-6, 1e-3, 21):
        controller.tick = diagnostics(state_error=error, reference_time=clocks.now - 100.0)
        supervisor.offer(X, 0)
        tick(supervisor)
        clocks.now += 0.1
    assert supervisor.health()[0] == OK
    for error in np.geomspace(1e-6, 1e-3, 21):
        controller.tick = diagnostics(state_error=error, reference_time=10.0)
        supervisor.offer(X, 0)
        tick(supervisor)
        clocks.now += 0.1
    assert supervisor.health()[0] == ERROR


def test_only_a_goal_change_restarts_the_divergence_watch_and_the_settings_reach_the_core():
    controller = StubController()
    supervisor, clocks, _ = make(controller, divergence_time=2.0)
    grow(supervisor, clocks, np.geomspace(1.0, 100.0, 21), controller)
    supervisor.configure({'horizon': 20})
    assert supervisor.health()[0] == ERROR and controller.configured == [{'horizon': 20}]


def test_no_divergence_is_reported_while_holding():
    controller = StubController()
    supervisor, clocks, _ = make(controller, divergence_time=2.0)
    grow(supervisor, clocks, np.geomspace(1.0, 100.0, 21), controller)
    clocks.now -= 0.1
    assert 'diverging' in supervisor.health()[1]
    supervisor.reject('unreadable')                     # still growing, but held
    assert 'diverging' not in supervisor.health()[1]


# -- statistics and the diagnostics content ----------------------------------------------------

KEYS = ['model', 'backend', 'horizon', 'predicted error', 'state error', 'sigma_min',
        'mean compute time [ms]', 'max compute time [ms]',
        f'mean compute time, last {RECENT_TICKS} ticks [ms]',
        f'p99 compute time, last {RECENT_TICKS} ticks [ms]', 'max |u|', 'ticks', 'overruns',
        'halvings', 'open-loop ticks', 'held ticks (u_d)', 're-seeds', 'last re-seed',
        'failed steps', 'state age [s]', 'enabled']


def test_before_any_tick_the_status_is_no_state_and_the_values_not_known():
    supervisor, _, _ = make()
    level, message, values = supervisor.health()
    assert (level, message) == (ERROR, 'publishing u_d: no state received yet')
    assert list(values) == KEYS
    assert [diagnostic_text(v) for v in values.values()] == [
        'unicycle', kernels.backend_label('numpy', UNICYCLE), '10', 'n/a', 'n/a', 'n/a', 'n/a',
        'n/a', 'n/a', 'n/a', '0', '0', '0', '0', '0', '0', '0', 'n/a', '0', 'n/a', 'True']


def test_the_ticks_counted_and_a_report_starts_a_new_window():
    controller = StubController(tick=diagnostics(halvings=2, open_loop=True, sigma_min=0.25,
                                                 reseeded='spent plan'))
    supervisor, clocks, _ = make(controller, sigma_min_warn=1e-6)
    clocks.now = 200.0
    supervisor.offer(X, 0)
    tick(supervisor, clocks, took=0.004)
    tick(supervisor, clocks, took=0.012)         # overran ts
    tick(supervisor)
    controller.error = RuntimeError('boom')
    tick(supervisor)                             # held: a failed step
    clocks.now = 200.5
    level, message, values = supervisor.report()
    assert level == WARN
    assert message == ("1 step(s) failed; last: the controller step failed (model 'unicycle'): "
                       'RuntimeError: boom; the plan is reset; 1 tick(s) overran the period '
                       '0.01 s; re-seeded the plan 3 time(s): spent plan')
    assert values['ticks'] == 3 and values['overruns'] == 1 and values['halvings'] == 6
    assert values['open-loop ticks'] == 3 and values['held ticks (u_d)'] == 1
    assert values['re-seeds'] == 3 and values['last re-seed'] == 'spent plan'
    assert values['failed steps'] == 1 and values['max |u|'] == 4.0
    assert values['max compute time [ms]'] == pytest.approx(12.0)
    assert values['mean compute time [ms]'] == pytest.approx(16.0 / 3)
    assert values['state age [s]'] == 0.5 and values['sigma_min'] == 0.25
    level, message, values = supervisor.health()   # the new window: the totals stay
    assert values['mean compute time [ms]'] is None and values['ticks'] == 3
    assert values[f'p99 compute time, last {RECENT_TICKS} ticks [ms]'] == pytest.approx(
        np.percentile([4.0, 12.0, 0.0], 99))
    assert level == ERROR and message.startswith('0 step(s) failed, none succeeded; last: ')


def test_the_status_says_what_is_wrong_and_else_controlling():
    controller = StubController(tick=diagnostics(sigma_min=1e-7))
    supervisor, clocks, _ = make(controller, sigma_min_warn=1e-6)
    supervisor.offer(X, 0)
    tick(supervisor)
    assert supervisor.report()[:2] == (WARN, 'D_k near-singular: sigma_min 1e-07 < 1e-06')
    supervisor.apply('sigma_min_warn', 0.0)
    tick(supervisor)
    assert supervisor.report()[:2] == (OK, 'controlling: predicted error 0.25')
    supervisor.enable(False)
    assert supervisor.health()[:2] == (WARN, 'disabled: publishing u_d')
    supervisor.clock_stopped = 1.5
    assert supervisor.health()[:2] == (ERROR, 'disabled: publishing u_d; node clock stopped '
                                              'for 1.5 s (wall): publishing u_d')
    assert supervisor.health()[2]['enabled'] is False


def test_a_tick_longer_than_ts_is_an_overrun():
    supervisor, clocks, _ = make()
    supervisor.offer(X, 0)
    tick(supervisor, clocks, took=0.01)
    assert supervisor.report()[:2] == (OK, 'controlling: predicted error 0.25')
    tick(supervisor, clocks, took=0.0105)
    assert supervisor.report()[:2] == (WARN, '1 tick(s) overran the period 0.01 s')
    assert supervisor.health()[2]['overruns'] == 1


def test_the_statistics_count_an_empty_command_and_a_nan_sigma():
    stats = TickStatistics()
    stats.add(diagnostics(sigma_min=math.nan), 0.001, TS, np.zeros(0))
    assert stats.max_input == 0.0 and stats.window_sigma == math.inf and stats.ticks == 1


def test_diagnostic_values_are_written_with_six_digits():
    assert [diagnostic_text(v) for v in (None, 1.0 / 3.0, 7, 'numba', True)] == [
        'n/a', '0.333333', '7', 'numba', 'True']


# -- the settings ------------------------------------------------------------------------------

def test_every_live_setting_reaches_its_rule():
    supervisor, _, _ = make()
    for name, value in zip(SUPERVISION_SETTINGS, (0.5, 1e-3, 3.0, 2.0, True, 0.02)):
        supervisor.apply(name, value)
    assert supervisor.watchdog.timeout == 0.5 and supervisor.sigma_min_warn == 1e-3
    assert supervisor.divergence.window == 3.0 and supervisor.clock_monitor.timeout == 2.0
    assert supervisor.delay.compensation is True and supervisor.delay.actuation_delay == 0.02
    with pytest.raises(KeyError, match="'horizon' is not a setting of the supervision"):
        supervisor.apply('horizon', 3)
    with pytest.raises(ValueError, match='timeout must be a finite number'):
        supervisor.apply('state_timeout', -1.0)
