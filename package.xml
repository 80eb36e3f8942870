<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gyrocompass_ros</name>
  <version>0.1.0</version>
  <description>Simulated gimballed inertial platform and its azimuth alignment (true north) by analytic double gyrocompassing and Kalman estimation; MCAP recording, replay and offline analysis.</description>
  <maintainer email="gyrocompass_ros@example.com">gyrocompass_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <!-- rosdistro keys (rosdep/python.yaml): rosdep install (from-paths src) brings these. -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- No rosdep key: mcap (plain), zstandard, lz4, dask/distributed, pyarrow, allantools
       (and hypothesis, which only the integrity search imports).
       Install them with pip install -r requirements.txt (which pins every non-ROS
       dependency).  test/integration/test_colcon_build.py checks this list against the
       package's imports. -->
  <test_depend>python3-pytest</test_depend>
  <!-- the benchmarks' peer: bench/bench_core.py times filterpy's Kalman step -->
  <test_depend>python3-filterpy-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
