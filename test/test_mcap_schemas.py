"""Tests of gradnmpc_ros.logs.mcap_io.schemas: type names and complete message definitions."""

from pathlib import Path
import sys

from gradnmpc_ros.logs import mcap_io
from gradnmpc_ros.logs.mcap_io import SchemaError
from mcap_samples import ament_prefix  # noqa: F401 - autouse: the ament index of the venv
import pytest

SEP = '=' * 80


def test_definition_of_a_nested_type_holds_each_dependency_once_in_the_msg_layout():
    text = mcap_io.message_definition('nav_msgs/msg/Path')
    headers = [line for line in text.splitlines() if line.startswith('MSG: ')]
    assert headers == ['MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time',
                       'MSG: geometry_msgs/PoseStamped', 'MSG: geometry_msgs/Pose',
                       'MSG: geometry_msgs/Point', 'MSG: geometry_msgs/Quaternion']
    assert text.count(SEP) == len(headers)
    assert text.startswith(Path(sys.prefix, 'share/nav_msgs/msg/Path.msg').read_text())
    for block in text.split(SEP + '\n')[1:]:
        assert block.startswith('MSG: ')


def test_definition_accepts_the_short_type_name():
    assert mcap_io.message_definition('std_msgs/Float64') == \
        mcap_io.message_definition('std_msgs/msg/Float64')


@pytest.mark.parametrize('name, error', [
    ('no_such_pkg/msg/Thing', SchemaError),
    ('std_msgs/msg/NoSuchType', SchemaError),
    ('not a type', ValueError),
])
def test_definition_of_an_unknown_type_is_an_error_naming_it(name, error):
    with pytest.raises(error, match=name.split('/')[-1] if '/' in name else 'pkg/msg/Type'):
        mcap_io.message_definition(name)


def test_dependencies_skip_primitives_comments_constants_and_bounds():
    text = ('# Header comment\nuint8 OK=0\nstring<=10 name\nfloat64[3] v\nPoint p\n'
            'geometry_msgs/Vector3[] vs  # trailing\nbuiltin_interfaces/msg/Time t\n')
    assert mcap_io.msg_dependencies(text, 'geometry_msgs') == [
        'geometry_msgs/Point', 'geometry_msgs/Vector3', 'builtin_interfaces/Time']
