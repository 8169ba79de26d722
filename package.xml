<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gradnmpc_ros</name>
  <version>0.1.0</version>
  <description>
    Gradient-based nonlinear MPC with predicted-error refinement (Wen and Jung) as ROS 2 nodes:
    a simulator, the controller, an experiment runner, MCAP recording, replay and plotting.
  </description>
  <maintainer email="gradnmpc_ros@example.com">gradnmpc_ros team</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS client library and interfaces used by the nodes -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <!-- rclpy's lifecycle support (rclpy.lifecycle): the nodes as managed (lifecycle) nodes -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- Third-party Python libraries by rosdep key -->
  <exec_depend>python3-numpy</exec_depend>
  <!-- optional: the compiled fast path of the core; without it the numpy path runs -->
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- MCAP logs (gradnmpc_ros/logs) use the PyPI packages mcap, mcap-ros2-support and rosbags.
       The rosdep database has no key for them (rosdistro rosdep/python.yaml has no python3-mcap*
       and no python3-rosbags* entry), so these three keys do not resolve yet: on a Jazzy install
       pass them to rosdep's skip-keys option and pip install mcap mcap-ros2-support rosbags. -->
  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-mcap-ros2-support</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>

  <!-- optional, for sweeps (gradnmpc_ros/sweep): progress bar, Dask cluster runs and the IPOPT
       baseline. python3-casadi has no rosdep key yet: skip it and pip install casadi. -->
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-casadi</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <!-- the documentation in doc/ (rosdoc2 or Sphinx builds it): Sphinx with MyST markdown -->
  <doc_depend>python3-sphinx</doc_depend>
  <doc_depend>python3-myst-parser</doc_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
