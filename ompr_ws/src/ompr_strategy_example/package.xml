<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ompr_strategy_example</name>
  <version>0.1.0</version>
  <description>An example contour control strategy for the OMPR contour controller, registered through the ompr_contour_ctrl.strategies entry point group: copy it to start your own.</description>
  <maintainer email="ompr-dev@example.org">OMPR contour control developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ompr_contour_ctrl</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
