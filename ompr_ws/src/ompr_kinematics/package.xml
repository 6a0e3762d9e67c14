<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ompr_kinematics</name>
  <version>0.1.0</version>
  <description>OMPR robot model: frames (eq. 1), serial wrist inverse solution (eqs. 2-10), 3UPS+UP parallel kinematics (eqs. 11-24) and dynamics (eqs. 25-27), the servo-axis model (Fig. 8, eq. 36), and the offline serial inverse solution node.</description>
  <maintainer email="ompr-dev@example.org">OMPR contour control developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>ompr_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- optional: numba (requirements/), the compiled 1 ms kernels of core/jit.py -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
