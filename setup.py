"""Build script of the gradnmpc_ros ament_python package."""

from glob import glob
import os

from gradnmpc_ros_entry import TOOLS
from setuptools import find_packages, setup

PACKAGE = 'gradnmpc_ros'
HERE = os.path.dirname(os.path.abspath(__file__))

# Executables installed to lib/gradnmpc_ros/ (setup.cfg), where `ros2 run` looks for them: each
# one's main is loaded through gradnmpc_ros_entry, so that a Ctrl-C while it loads is quiet.
ENTRY_POINTS = {name: f'gradnmpc_ros_entry:{name}' for name in TOOLS}


def _share(pattern):
    """Return the files matching a glob pattern relative to this directory (none is fine)."""
    return sorted(
        os.path.relpath(path, HERE) for path in glob(os.path.join(HERE, pattern))
        if os.path.isfile(path))


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, PACKAGE + '.*', 'sim_nodes', 'sim_nodes.*']),
    py_modules=['gradnmpc_ros_entry'],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', _share('config/*.yaml')),
        ('share/' + PACKAGE + '/config/tracking', _share('config/tracking/*.yaml')),
        ('share/' + PACKAGE + '/launch', _share('launch/*.launch.py')),
        ('share/' + PACKAGE + '/sweeps', _share('sweeps/*.yaml')),
    ],
    # Only numpy is a pip requirement: rclpy, the message packages, matplotlib, PyYAML and the
    # MCAP libraries come from ROS / rosdep (package.xml), or in a venv from scripts/bootstrap.
    install_requires=['setuptools', 'numpy'],
    zip_safe=True,
    maintainer='gradnmpc_ros team',
    maintainer_email='gradnmpc_ros@example.com',
    description='Gradient-based NMPC with predicted-error refinement (Wen & Jung) for ROS 2.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': ['%s = %s' % item for item in ENTRY_POINTS.items()],
    },
)
