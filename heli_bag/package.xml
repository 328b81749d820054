<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_bag</name>
  <version>0.1.0</version>
  <description>Bag files for heli on rosbags alone (no rclpy): a rosbag2 writer that survives a kill, type definitions from .msg files, reading bags back.</description>
  <maintainer email="heli@example.org">heli developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>heli_msgs</exec_depend>
  <exec_depend>heli_common</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
