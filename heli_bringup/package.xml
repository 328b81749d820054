<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_bringup</name>
  <version>0.1.0</version>
  <description>The heli command: run scenarios, record bags, analyze runs, design and tune gains.</description>
  <maintainer email="heli@example.org">heli developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>heli_msgs</exec_depend>
  <exec_depend>heli_common</exec_depend>
  <exec_depend>heli_plant</exec_depend>
  <exec_depend>heli_hardware</exec_depend>
  <exec_depend>heli_control</exec_depend>
  <exec_depend>heli_estimator</exec_depend>
  <exec_depend>heli_joystick</exec_depend>
  <exec_depend>heli_analysis</exec_depend>
  <exec_depend>heli_record</exec_depend>
  <exec_depend>heli_foxglove</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-ruamel.yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
