"""
Generated bad input, with hypothesis: refused with a reason, never a crash.

The parameter table (:mod:`gradnmpc_ros.ros.params`) takes any value of any kind and either
accepts it (then it is of the parameter's kind and obeys its rule) or returns one line naming
the parameter; the message readers (:mod:`gradnmpc_ros.ros.conversions`) take any message and
any bytes and either return a finite vector of the expected size or raise ValueError. No other
exception type escapes, for any generated input.
"""

import math

from geometry_msgs.msg import Point
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import Quaternion
from geometry_msgs.msg import Twist
from geometry_msgs.msg import TwistStamped
from gradnmpc_ros.ros import conversions as cv
from gradnmpc_ros.ros import param_table
from gradnmpc_ros.ros import params as P
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import MultiArrayDimension

# No example database on disk, no deadline (the machine is shared: speed is not under test).
FUZZ = settings(max_examples=150, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
LABELS = ('x', 'y', 'theta')
DIMS = {'n': 3, 'm': 2}
SPECS = [spec for table in P.TABLES.values() for spec in table]

floats = st.floats(allow_nan=True, allow_infinity=True)
scalars = st.one_of(st.none(), st.booleans(), st.integers(), floats, st.text(max_size=8),
                    st.binary(max_size=8))
# Any plain Python value a YAML file, a -p rule or a caller could hand over.
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.tuples(inner, inner),
    st.dictionaries(st.text(max_size=4), inner, max_size=3)), max_leaves=10)


@FUZZ
@given(spec=st.sampled_from(SPECS), value=values, dims=st.sampled_from([None, DIMS]))
def test_any_value_is_accepted_as_its_kind_or_refused_with_one_line_naming_it(spec, value, dims):
    reason = spec.refusal(value, dims)
    if reason is None:
        assert spec.kind_problem(value) is None
        assert spec.check(value, dims) is None
    else:
        assert isinstance(reason, str) and reason.startswith(f'{spec.name}: ')
        assert '\n' not in reason and '(got ' in reason


# Every rclpy parameter type with a value of that type: what -p, a params file and
# SetParameters can deliver.
_int64 = st.integers(-2 ** 63, 2 ** 63 - 1)
parameters = st.one_of(
    st.builds(lambda v: (Parameter.Type.BOOL, v), st.booleans()),
    st.builds(lambda v: (Parameter.Type.INTEGER, v), _int64),
    st.builds(lambda v: (Parameter.Type.DOUBLE, v), floats),
    st.builds(lambda v: (Parameter.Type.STRING, v), st.text(max_size=8)),
    st.builds(lambda v: (Parameter.Type.BOOL_ARRAY, v), st.lists(st.booleans(), max_size=4)),
    st.builds(lambda v: (Parameter.Type.INTEGER_ARRAY, v), st.lists(_int64, max_size=4)),
    st.builds(lambda v: (Parameter.Type.DOUBLE_ARRAY, v), st.lists(floats, max_size=4)),
    st.builds(lambda v: (Parameter.Type.STRING_ARRAY, v),
              st.lists(st.text(max_size=4), max_size=4)),
    st.builds(lambda v: (Parameter.Type.BYTE_ARRAY, v),
              st.lists(st.binary(min_size=1, max_size=1), max_size=4)),
    st.just((Parameter.Type.NOT_SET, None)),
)


@FUZZ
@given(spec=st.sampled_from(SPECS), param=parameters)
def test_any_rclpy_parameter_is_validated_or_refused_with_its_reason(spec, param):
    kind, value = param
    table = P.TABLES['sim'] if spec in P.SIM_PARAMS.params else P.CONTROLLER_PARAMS
    result = table.validate([Parameter(spec.name, kind, value)], table.defaults(), DIMS)
    assert result.successful or result.reason.startswith(f'{spec.name}: ')
    try:
        param_table._check_override(spec, P.coerce(spec, Parameter(spec.name, kind, value)))
    except P.ParameterError as error:
        assert error.name == spec.name and '\n' not in str(error)


@FUZZ
@given(spec=st.sampled_from(list(P.CONTROLLER_PARAMS)), param=parameters)
def test_set_parameters_refuses_any_wrong_value_with_a_reason_and_keeps_the_old(
        controller_table_node, spec, param):
    kind, value = param
    before = P.CONTROLLER_PARAMS.values(controller_table_node)
    result = controller_table_node.set_parameters([Parameter(spec.name, kind, value)])[0]
    after = P.CONTROLLER_PARAMS.values(controller_table_node)
    if result.successful:
        assert P.CONTROLLER_PARAMS.check_values(after, DIMS) is None
    else:
        assert result.reason and after == before


# -- message readers -----------------------------------------------------------------------------

names = st.lists(st.sampled_from(LABELS + ('z', '', 'theta ')), max_size=4)
positions = st.lists(floats, max_size=5)


def _refused_or_finite(read, size):
    """Call ``read()``: a finite vector of ``size`` values, or a ValueError with a message."""
    try:
        out = read()
    except ValueError as error:
        assert str(error)
        return None
    assert isinstance(out, np.ndarray) and out.shape == (size,)
    assert np.isfinite(out).all()
    return out


@FUZZ
@given(position=positions, name=names, sec=st.integers(-2 ** 31, 2 ** 31 - 1),
       nanosec=st.integers(0, 2 ** 32 - 1))
def test_any_joint_state_is_read_or_refused(position, name, sec, nanosec):
    msg = JointState(name=name, position=position)
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    _refused_or_finite(lambda: cv.from_joint_state(msg, LABELS), 3)
    reader = cv.JointStateReader(LABELS)

    def raw():
        _, values, parsed = reader.read(serialize_message(msg))
        return reader.state(values, parsed)
    _refused_or_finite(raw, 3)


@st.composite
def _damaged(draw, message):
    """Bytes of ``message`` cut short, with bytes overwritten, or with bytes added."""
    data = bytearray(serialize_message(message))
    for _ in range(draw(st.integers(0, 4))):
        at = draw(st.integers(0, len(data) - 1))
        data[at] = draw(st.integers(0, 255))
    cut = draw(st.integers(0, len(data) + 8))
    return bytes(data[:cut]) + draw(st.binary(max_size=8)) * (cut > len(data))


_good_state = JointState(name=list(LABELS), position=[1.0, 2.0, 0.5])


@FUZZ
@given(raw=st.one_of(st.binary(max_size=200), _damaged(_good_state),
                     _damaged(JointState(position=[1.0, 2.0, 0.5]))))
def test_any_bytes_on_the_state_topic_are_read_or_refused(raw):
    reader = cv.JointStateReader(LABELS)

    def read():
        _, values, parsed = reader.read(raw)
        return reader.state(values, parsed)
    _refused_or_finite(read, 3)


@st.composite
def float64_arrays(draw):
    """Return a Float64MultiArray with any data, any layout dims and any data offset."""
    dims = draw(st.lists(st.builds(
        MultiArrayDimension, label=st.text(max_size=3), size=st.integers(0, 2 ** 32 - 1),
        stride=st.integers(0, 2 ** 32 - 1)), max_size=3))
    msg = Float64MultiArray(data=draw(st.lists(floats, max_size=6)))
    msg.layout.dim = dims
    msg.layout.data_offset = draw(st.integers(0, 2 ** 32 - 1))
    return msg


@FUZZ
@given(msg=float64_arrays(), size=st.sampled_from([None, 2, 3]))
def test_any_float64_array_is_read_or_refused(msg, size):
    try:
        out = cv.from_float64_array(msg, size, 'cmd')
    except ValueError as error:
        assert str(error).startswith('cmd: ')
        return
    assert np.isfinite(out).all()
    assert size is None or out.size == size


@FUZZ
@given(raw=st.one_of(st.binary(max_size=80),
                     _damaged(Float64MultiArray(data=[0.1, -0.2])),
                     float64_arrays().map(serialize_message)))
def test_any_bytes_on_the_command_topic_are_read_or_refused(raw):
    _refused_or_finite(lambda: cv.VectorReader(2, 'cmd')(raw), 2)


quaternions = st.builds(Quaternion, x=floats, y=floats, z=floats, w=floats)


@FUZZ
@given(x=floats, y=floats, q=quaternions)
def test_any_odometry_and_goal_pose_is_read_or_refused(x, y, q):
    odom = Odometry()
    odom.pose.pose.position = Point(x=x, y=y)
    odom.pose.pose.orientation = q
    out = _refused_or_finite(lambda: cv.from_odometry(odom), 3)
    if out is not None:
        assert -math.pi <= out[2] <= math.pi
    goal = PoseStamped()
    goal.pose.position, goal.pose.orientation = odom.pose.pose.position, q
    _refused_or_finite(lambda: cv.pose_to_goal(goal), 3)


@FUZZ
@given(q=quaternions)
def test_a_quaternion_of_any_finite_size_gives_the_yaw_of_its_direction(q):
    comps = np.array([q.x, q.y, q.z, q.w])
    scale = np.abs(comps).max()
    try:
        yaw = cv.quaternion_to_yaw(q)
    except ValueError as error:
        assert not np.isfinite(comps).all() or scale == 0 or \
            scale * np.linalg.norm(comps / scale) < 1e-12, error
        return
    # the same direction at a moderate size (largest component 1) has the same yaw
    moderate = Quaternion(**dict(zip('xyzw', (comps / scale).tolist())))
    assert yaw == pytest.approx(cv.quaternion_to_yaw(moderate), abs=1e-12)


@FUZZ
@given(linear=floats, angular=floats, stamped=st.booleans())
def test_any_twist_is_read_or_refused(linear, angular, stamped):
    twist = Twist()
    twist.linear.x, twist.angular.z = linear, angular
    msg = TwistStamped(twist=twist) if stamped else twist
    _refused_or_finite(lambda: cv.twist_to_input(msg), 2)


def test_a_state_cut_short_is_refused():
    raw = serialize_message(_good_state)
    reader = cv.JointStateReader(LABELS)
    with pytest.raises(ValueError):
        reader.state(*reader.read(raw[:len(raw) // 2])[1:])
