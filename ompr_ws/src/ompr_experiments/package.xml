<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ompr_experiments</name>
  <version>0.1.0</version>
  <description>OMPR experiments: rosbag2 MCAP recorder node, bag inspection tool, experiment configs and the paper's experiment matrix.</description>
  <maintainer email="ompr-dev@example.org">OMPR contour control developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ompr_msgs</exec_depend>
  <exec_depend>ompr_kinematics</exec_depend>
  <exec_depend>ompr_contour_ctrl</exec_depend>
  <exec_depend>ompr_sim_plant</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <!-- pip only, pinned in requirements/ (no rosdep key): mcap, mcap-ros2-support -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
