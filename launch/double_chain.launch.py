"""
Launch the simulator, the controller and optionally the recorder: the double_chain example.

    ros2 launch gradnmpc_ros double_chain.launch.py [config:=double_chain_constrained.yaml]
        [record:=true] [output:=runs/double_chain.mcap] [namespace:=robot1]

`config` is a file name in share/gradnmpc_ros/config/ or a path; the simulator runs in real
time (the shipped configs' `lockstep: false`).
"""

from gradnmpc_ros.launch_description import example_launch_description

EXAMPLE = 'double_chain'


def generate_launch_description():
    """Return the launch description of the double_chain example."""
    return example_launch_description(EXAMPLE)
