<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lrmpc_ros</name>
  <version>0.1.0</version>
  <description>Learning tube-based robust MPC (GP load-current estimator) for voltage control of islanded AC microgrids: plant simulator, per-DG controllers, droop layer, orchestrator and monitoring.</description>
  <maintainer email="lrmpc-ros@example.org">lrmpc_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- what the code imports at run time (rclpy, the message packages, the ament index) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- pip keys: rosbags (bag writing and reading), daqp (the default QP solver) and osqp
       (the optional one); daqp and osqp have no rosdep key of their own, so on a system
       ROS 2 install `pip install daqp osqp` (README) -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-daqp-pip</exec_depend>
  <exec_depend>python3-osqp-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-sklearn</test_depend>
  <test_depend>python3-mcap-ros2-support-pip</test_depend>
  <!-- the reference QP solver of the tests (pip key, no rosdep key) -->
  <test_depend>python3-clarabel-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
