"""
Launch the simulator, the controller and optionally the recorder: the satellite example.

    ros2 launch gradnmpc_ros satellite.launch.py [config:=satellite_constrained.yaml]
        [record:=true] [output:=runs/satellite.mcap] [namespace:=robot1]

`config` is a file name in share/gradnmpc_ros/config/ or a path; the simulator runs in real
time (the shipped configs' `lockstep: false`).
"""

from gradnmpc_ros.launch_description import example_launch_description

EXAMPLE = 'satellite'


def generate_launch_description():
    """Return the launch description of the satellite example."""
    return example_launch_description(EXAMPLE)
