<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>decel_drag_ros</name>
  <version>0.1.0</version>
  <description>Real-time prediction of decelerating-parachute drag and riser loads
    (Potvin et al., "New Model of Decelerating Bluff-Body Drag") from live telemetry.</description>
  <maintainer email="decel-drag@example.com">decel_drag_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS: the node, the player and the recorder; message packages of every topic -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <!-- launch/decel_drag.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- Python: the estimator, the recordings (MCAP chunks in zstd or lz4) and the report -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- pip-only: mcap (PyPI mcap, pinned in requirements.txt) has no rosdep key; install it
       with pip install -r requirements.txt -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>ament_index_python</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <!-- pip-only: rosbags (PyPI rosbags, pinned in requirements.txt; the tests read the package's
       recordings with it) has no rosdep key -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
