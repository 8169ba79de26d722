"""Tests of gradnmpc_ros.ros.conversions.messages: round trips and bad input."""

import math

from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import Quaternion
from geometry_msgs.msg import Twist
from geometry_msgs.msg import TwistStamped
from gradnmpc_ros.ros import conversions as cv
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import MultiArrayDimension

LABELS = ('x', 'y', 'theta')


@pytest.mark.parametrize('ns', [0, 1, 999_999_999, 1_000_000_000, 12_345_678_901_234])
def test_stamp_round_trip_is_exact(ns):
    stamp = cv.ns_to_stamp(ns)
    assert 0 <= stamp.nanosec < 1_000_000_000
    assert cv.stamp_to_ns(stamp) == ns
    assert cv.stamp_to_ns(cv.clock_message(ns).clock) == ns


def test_negative_stamp_is_refused():
    with pytest.raises(ValueError, match='>= 0'):
        cv.ns_to_stamp(-1)


def test_joint_state_round_trip_keeps_labels_values_and_stamp():
    x = np.array([0.25, -5.0, 1e-12])
    msg = cv.to_joint_state(x, LABELS, 1_500_000_000, frame_id='odom')
    assert list(msg.name) == list(LABELS)
    assert cv.stamp_to_ns(msg.header.stamp) == 1_500_000_000
    assert msg.header.frame_id == 'odom'
    np.testing.assert_array_equal(cv.from_joint_state(msg, LABELS), x)


def test_joint_state_names_in_another_order_are_reordered():
    msg = JointState(name=['theta', 'x', 'y'], position=[3.0, 1.0, 2.0])
    np.testing.assert_array_equal(cv.from_joint_state(msg, LABELS), [1.0, 2.0, 3.0])


def test_joint_state_without_names_is_read_in_label_order():
    msg = JointState(position=[1.0, 2.0, 3.0])
    np.testing.assert_array_equal(cv.from_joint_state(msg, LABELS), [1.0, 2.0, 3.0])


@pytest.mark.parametrize('names, position, match', [
    (['x', 'y', 'theta'], [1.0, 2.0], 'expected 3 positions'),
    ([], [1.0, 2.0, 3.0, 4.0], 'expected 3 positions'),
    (['x', 'y', 'z'], [1.0, 2.0, 3.0], 'not the state labels'),
    (['x', 'y'], [1.0, 2.0, 3.0], 'not the state labels'),
    (['x', 'y', 'theta'], [1.0, float('nan'), 3.0], 'non-finite value nan at index 1'),
    ([], [1.0, 2.0, float('inf')], 'non-finite value inf at index 2'),
])
def test_bad_joint_state_raises_with_the_reason(names, position, match):
    with pytest.raises(ValueError, match=match):
        cv.from_joint_state(JointState(name=names, position=position), LABELS)


def test_joint_state_with_wrong_label_count_is_refused_on_write():
    with pytest.raises(ValueError, match='labels'):
        cv.to_joint_state([1.0, 2.0], LABELS, 0)


def test_float64_array_vector_round_trip_has_no_layout():
    msg = cv.to_float64_array([0.5, -0.25])
    assert len(msg.layout.dim) == 0
    np.testing.assert_array_equal(cv.from_float64_array(msg, 2), [0.5, -0.25])


def test_float64_array_matrix_round_trip_uses_row_major_layout():
    arr = np.arange(12.0).reshape(4, 3)
    msg = cv.to_float64_array(arr)
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [
        ('rows', 4, 12), ('cols', 3, 3)]
    np.testing.assert_array_equal(cv.from_float64_array(msg), arr)


@pytest.mark.parametrize('data, size, dims, match', [
    ([1.0], 2, [], 'cmd: expected 2 values, got 1'),
    ([1.0, 2.0, 3.0], 2, [], 'cmd: expected 2 values, got 3'),
    ([1.0, float('nan')], 2, [], 'cmd: non-finite'),
    ([1.0, 2.0, 3.0], None, [(2, 2), (2, 1)], 'layout 2x2'),
    ([1.0] * 8, None, [(2, 4), (2, 2), (2, 1)], '3 dims'),
])
def test_bad_float64_array_raises_with_the_reason(data, size, dims, match):
    msg = Float64MultiArray(data=data)
    msg.layout.dim = [MultiArrayDimension(size=s, stride=t) for s, t in dims]
    with pytest.raises(ValueError, match=match):
        cv.from_float64_array(msg, size, what='cmd')


def test_three_dimensional_array_cannot_be_packed():
    with pytest.raises(ValueError, match='shape'):
        cv.to_float64_array(np.zeros((2, 2, 2)))


@pytest.mark.parametrize('yaw', [0.0, 0.3, -1.2, math.pi / 2, 3.0, -3.0])
def test_yaw_quaternion_round_trip(yaw):
    q = cv.yaw_to_quaternion(yaw)
    assert math.isclose(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2, 1.0)
    assert cv.quaternion_to_yaw(q) == pytest.approx(yaw, abs=1e-12)


def test_yaw_outside_pi_comes_back_wrapped():
    assert cv.quaternion_to_yaw(cv.yaw_to_quaternion(2 * math.pi + 0.5)) == pytest.approx(0.5)


def test_unnormalized_quaternion_gives_its_yaw():
    q = cv.yaw_to_quaternion(0.7)
    scaled = Quaternion(x=0.0, y=0.0, z=3 * q.z, w=3 * q.w)
    assert cv.quaternion_to_yaw(scaled) == pytest.approx(0.7)


@pytest.mark.parametrize('q, match', [
    (Quaternion(x=0.0, y=0.0, z=0.0, w=0.0), 'zero quaternion'),
    (Quaternion(x=0.0, y=0.0, z=float('nan'), w=1.0), 'non-finite'),
])
def test_bad_quaternion_raises(q, match):
    with pytest.raises(ValueError, match=match):
        cv.quaternion_to_yaw(q)


def test_odometry_follows_rep105_and_round_trips():
    msg = cv.to_odometry([1.0, -2.0, 0.4], 2_000_000_000, u=[0.3, -0.1])
    assert msg.header.frame_id == 'odom'
    assert msg.child_frame_id == 'base_link'
    assert cv.stamp_to_ns(msg.header.stamp) == 2_000_000_000
    assert (msg.twist.twist.linear.x, msg.twist.twist.angular.z) == (0.3, -0.1)
    np.testing.assert_allclose(cv.from_odometry(msg), [1.0, -2.0, 0.4], atol=1e-12)


def test_odometry_with_nan_position_is_refused():
    msg = Odometry()
    msg.pose.pose.position.x = float('nan')
    msg.pose.pose.orientation.w = 1.0
    with pytest.raises(ValueError, match='odom position'):
        cv.from_odometry(msg)


def test_twist_and_twist_stamped_round_trip_to_unicycle_input():
    plain = cv.input_to_twist([0.5, -0.2])
    assert isinstance(plain, Twist)
    assert (plain.linear.x, plain.angular.z) == (0.5, -0.2)
    stamped = cv.input_to_twist_stamped([0.5, -0.2], 7, frame_id='base_link')
    assert isinstance(stamped, TwistStamped)
    assert cv.stamp_to_ns(stamped.header.stamp) == 7
    np.testing.assert_array_equal(cv.twist_to_input(plain), [0.5, -0.2])
    np.testing.assert_array_equal(cv.twist_to_input(stamped), [0.5, -0.2])


def test_twist_components_a_unicycle_cannot_follow_are_ignored():
    msg = Twist()
    msg.linear.x, msg.linear.y, msg.angular.x, msg.angular.z = 1.0, 9.0, 9.0, 2.0
    np.testing.assert_array_equal(cv.twist_to_input(msg), [1.0, 2.0])


def test_twist_with_nan_is_refused():
    msg = Twist()
    msg.angular.z = float('nan')
    with pytest.raises(ValueError, match='non-finite'):
        cv.twist_to_input(msg)


def test_goal_pose_gives_x_y_yaw():
    msg = PoseStamped()
    msg.pose.position.x, msg.pose.position.y = 3.0, 4.0
    msg.pose.orientation = cv.yaw_to_quaternion(-0.5)
    np.testing.assert_allclose(cv.pose_to_goal(msg), [3.0, 4.0, -0.5])


def test_path_has_one_pose_per_predicted_step_stamped_ts_apart():
    states = np.column_stack([np.linspace(0, 1, 11), np.zeros(11), np.linspace(0, 0.5, 11)])
    path = cv.trajectory_to_path(states, 1_000_000_000, 0.01)
    assert len(path.poses) == 11
    assert path.header.frame_id == 'odom'
    assert cv.stamp_to_ns(path.poses[10].header.stamp) == 1_100_000_000
    assert path.poses[10].pose.position.x == 1.0
    assert cv.quaternion_to_yaw(path.poses[10].pose.orientation) == pytest.approx(0.5)


def test_path_needs_three_columns():
    with pytest.raises(ValueError, match=r'\(M\+1, 3\)'):
        cv.trajectory_to_path(np.zeros((5, 2)), 0, 0.01)
