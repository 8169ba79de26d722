"""
One table of every parameter of the `sim` and `controller` nodes.

Each parameter is a :class:`~gradnmpc_ros.ros.param_table.Param` (name, type, default, range,
description). The same table declares the parameters on a node with typed descriptors,
validates ``ros2 param set`` in an on-set-parameters callback, and renders the reference pages'
Markdown tables (:func:`markdown_table`); how is in :mod:`gradnmpc_ros.ros.param_table`, and the
lenient forms of a value (``ts: 1``, ``u_max: []``) in :mod:`gradnmpc_ros.ros.param_kinds`. The
names the nodes and tools use are handed on here too.
"""

from gradnmpc_ros.ros.param_kinds import coerce, plain_value
from gradnmpc_ros.ros.param_table import Param, ParameterError, ParamTable

__all__ = [
    'Param', 'ParameterError', 'ParamTable', 'SIM_PARAMS', 'CONTROLLER_PARAMS', 'TABLES', 'coerce',
    'markdown_table', 'plain_value', 'SENSIBLE_MAGNITUDE',
]

# Largest |value| of a goal or state component and of an input bound the controller accepts:
# far beyond any robot (1e9 m is 25 times around the earth) and far below what overflows the
# predicted error (|x|^2 of 1e308), so a finite but absurd value is refused with its reason.
SENSIBLE_MAGNITUDE = 1e9

_MODEL = ('model name: unicycle, double_chain, satellite, grimm, or an import string '
          '`pkg.mod:factory`: the node calls `factory(ts=ts)`, which returns the model')

SIM_PARAMS = ParamTable('sim', (
    Param('model', 'string', 'unicycle', _MODEL, read_only=True),
    Param('ts', 'double', 0.01,
          'sampling period [s]: one simulation step; the real-time timer runs at 1/ts',
          min=0.0, min_exclusive=True, max=3600.0, read_only=True),
    Param('x0', 'double_array', (),
          "initial state, also the target of `~/reset`; empty = the paper example's x0 "
          '(zeros for a model without one); a change takes effect at the next reset',
          length='n', empty_ok=True),
    Param('integrator', 'string', 'euler',
          "`euler` is exactly the model's discrete map f (the paper's (2)); `rk4` integrates "
          'the continuous model g(x)u with `substeps` steps per tick',
          choices=('euler', 'rk4'), read_only=True),
    Param('substeps', 'integer', 1, 'RK4 sub-steps per tick (ignored by euler)',
          min=1, max=10000, read_only=True),
    Param('process_noise', 'double', 0.0,
          'standard deviation of the Gaussian noise added to every state component each step; '
          '0 = no noise', min=0.0),
    Param('seed', 'integer', 0,
          'seed of the noise generator; a change takes effect at the next reset', min=0),
    Param('cmd_timeout', 'double', 0.0,
          'simulated seconds without a valid command after which the input falls back to u_d '
          '(zero input); 0 disables', min=0.0),
    Param('lockstep', 'bool', False,
          'step only when the command answering the last published state arrived (or '
          '`lockstep_timeout` passed); publishes /clock from 0; deterministic and as fast as '
          'the CPU allows', read_only=True),
    Param('wait_for_readers', 'integer', 0,
          'matched subscribers `state` must have before the simulation starts: lockstep '
          'publishes state 0 only then (and needs at least 1), real time steps only then (e.g. '
          '3 for the controller, a recorder and a monitor, so that none misses the first '
          'steps); 0 = start at once', min=0, max=1000, read_only=True),
    Param('lockstep_timeout', 'double', 5.0,
          'wall-clock seconds to wait for the command in lockstep before stepping with the held '
          'input (with a warning); 0 = wait forever', min=0.0),
    Param('wait_for_recorder', 'bool', False,
          'lockstep: publish state 0 only once a recorder (its `recorder/stored` progress) is '
          'matched; whether or not set, a matched recorder holds every step until it has '
          'stored the last state and command (or `lockstep_timeout` passed, with a warning)',
          read_only=True),
    Param('publish_clock', 'bool', False,
          'publish /clock (simulated time) in real-time mode too (lockstep always does)',
          read_only=True),
    Param('stamped_cmd_vel', 'bool', True,
          "unicycle: `cmd_vel` is geometry_msgs/TwistStamped (as Jazzy's diff_drive_controller); "
          'false = plain Twist', read_only=True),
    Param('odom_frame', 'string', 'odom', 'frame id of `odom` (REP 105)'),
    Param('base_frame', 'string', 'base_link', 'child frame id of `odom` (REP 105)'),
))

CONTROLLER_PARAMS = ParamTable('controller', (
    Param('model', 'string', 'unicycle', _MODEL + ' (must match the simulator)', read_only=True),
    Param('ts', 'double', 0.01,
          "tick period [s] on the node clock (`use_sim_time` works) and the model's sampling "
          'period', min=0.0, min_exclusive=True, max=3600.0, read_only=True),
    Param('horizon', 'integer', 10, 'prediction horizon M [ticks]; effective at the next tick',
          min=1, max=100000),
    Param('u_max', 'double_array', (),
          'input saturation levels (28), one per input; empty = unconstrained; effective at '
          'the next tick', min=0.0, min_exclusive=True, max=SENSIBLE_MAGNITUDE, length='m',
          empty_ok=True),
    Param('goal', 'double_array', (),
          "desired state x_d; empty = the model's default goal; effective at the next tick",
          min=-SENSIBLE_MAGNITUDE, max=SENSIBLE_MAGNITUDE, length='n', empty_ok=True),
    Param('path_speed', 'double', 0.5,
          'cruise speed [m/s] along a `plan` (unicycle) whose poses are not stamped in '
          'increasing time: the path is timed along its length at this speed, slower where its '
          'curvature and `u_max` demand; read when a plan arrives', min=0.0,
          min_exclusive=True, max=1000.0),
    Param('h0', 'double', 1.0, 'initial step size h of the update (10)/(12), per tick',
          min=0.0, min_exclusive=True),
    Param('h_min', 'double', 1e-6,
          'smallest step size of the Armijo halving; below it the tick keeps the shifted plan',
          min=0.0, min_exclusive=True),
    Param('refinement', 'string', 'newton', 'update direction of the input sequence',
          choices=('newton', 'steepest_descent', 'levenberg_marquardt')),
    Param('error_tolerance', 'double', 0.0,
          'predicted error below which the tick skips the refinement; 0 = off', min=0.0),
    Param('reseed', 'string', 'auto',
          'auto: a plan that has decayed to u_d (the singular control) while the state is far '
          'from the goal, after a push, a new goal or a restart, is replaced by a fresh random '
          'sequence (remark after Theorem 1), and so is one on which the search fails; off: the '
          "paper's Algorithm 1 as printed (a parked unicycle that is pushed never moves again)",
          choices=('auto', 'off')),
    Param('reseed_threshold', 'double', 1e-3,
          'state error |x - x_d| above which a spent plan is re-seeded', min=0.0),
    Param('reseed_candidates', 'integer', 4,
          'random sequences a re-seed draws; each runs M predicted ticks on the model and the '
          'one that converges with the smallest peak |u - u_d| is used (cuts the heavy tail '
          'of commands after a push; M ticks of work each, on the re-seeding tick only); 1 = one '
          'draw; not used when every input is bounded by u_max, nor when K M^2 > 400 (K = 4: '
          'M > 10), where it would take many ticks', min=1, max=64),
    Param('delay_compensation', 'bool', True,
          'timer ticks: apply the commands already sent that act before this one (from the '
          "state's stamp, the time now and actuation_delay) to the state through the model, and "
          'plan from where the command will act; false = plan from the measured state'),
    Param('actuation_delay', 'double', 0.0,
          'time from publishing a command to the plant using it [s], beyond this tick (transport, '
          'motor driver); the next plant step after it is the first to use the command',
          min=0.0, max=10.0),
    Param('initial_sequence', 'string', 'zeros',
          'initial input sequence u_{0,M}: zeros, or small random values (needed where zero '
          'input is singular, e.g. the unicycle); used at start and after `~/reset`',
          choices=('zeros', 'random')),
    Param('seed', 'integer', 0, 'seed of the random initial sequence', min=0),
    Param('state_timeout', 'double', 1.0,
          'a state older than this [s, node clock] gives u_d (zero input); 0 disables', min=0.0),
    Param('interface', 'string', 'vector',
          '`vector`: subscribe `state`, publish `cmd`; `diff_drive` (unicycle): subscribe '
          '`odom`, publish `cmd_vel`', choices=('vector', 'diff_drive'), read_only=True),
    Param('stamped_cmd_vel', 'bool', True,
          'diff_drive: publish geometry_msgs/TwistStamped; false = plain Twist', read_only=True),
    Param('publish_predicted', 'bool', True,
          'publish `~/predicted_states` (and `~/predicted_path` for the unicycle) each tick'),
    Param('tick_on_state', 'bool', False,
          'tick when a state message arrives instead of on the timer: every state is answered '
          'exactly once with the command computed from it (use with the simulator in '
          'lockstep); false = tick on a timer of period ts on the node clock', read_only=True),
    Param('wait_for_readers', 'integer', 0,
          'subscribers that the command and every per-tick output topic must have matched '
          'before the first tick acts (e.g. 1 for a recorder, so that it misses no tick; until '
          'then a timer tick publishes u_d and a tick_on_state one does not answer); 0 = act at '
          'once', min=0, max=1000, read_only=True),
    Param('sigma_min_warn', 'double', 1e-6,
          '/diagnostics warns when sigma_min(D_k) falls below this (near-singular gradient '
          'matrix, Wen & Jung Sec. II.B); 0 disables the warning', min=0.0),
    Param('divergence_time', 'double', 2.0,
          '/diagnostics warns (ERROR at ten-fold) when the state error |x - x_d| has grown '
          'for this long [s, node clock]: the means of the four quarters of that time increase '
          'and the last is at least twice the first; 0 disables', min=0.0, max=3600.0),
    Param('clock_timeout', 'double', 1.0,
          'timer ticks: wall seconds the node clock may stand still (use_sim_time with no '
          '/clock, a paused simulator) before the controller publishes u_d, logs and reports '
          'ERROR on /diagnostics on a wall-clock timer; 0 disables', min=0.0, max=3600.0),
    Param('diagnostics_period', 'double', 1.0,
          'period of the /diagnostics summary [s, node clock]; 0 disables', min=0.0,
          read_only=True),
))

TABLES = {'sim': SIM_PARAMS, 'controller': CONTROLLER_PARAMS}


def markdown_table(node: str) -> str:
    """Render the README parameter table of ``node`` (``'sim'`` or ``'controller'``)."""
    try:
        return TABLES[node].markdown()
    except KeyError:
        raise ValueError(f'node must be one of {", ".join(TABLES)} (got {node!r})') from None
