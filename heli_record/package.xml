<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_record</name>
  <version>0.1.0</version>
  <description>The recorder node and heli record: the heli topics into a rosbag2 bag, raw, with their type definitions.</description>
  <maintainer email="heli@example.org">heli developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>heli_common</exec_depend>
  <exec_depend>heli_bag</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>heli_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
