"""
Launch the simulator, the controller and optionally the recorder: the grimm example.

    ros2 launch gradnmpc_ros grimm.launch.py [config:=grimm_disturbed.yaml]
        [record:=true] [output:=runs/grimm.mcap] [namespace:=robot1]

`config` is a file name in share/gradnmpc_ros/config/ or a path; the simulator runs in real
time (the shipped configs' `lockstep: false`).
"""

from gradnmpc_ros.launch_description import example_launch_description

EXAMPLE = 'grimm'


def generate_launch_description():
    """Return the launch description of the grimm example."""
    return example_launch_description(EXAMPLE)
