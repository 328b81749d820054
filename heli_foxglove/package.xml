<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_foxglove</name>
  <version>0.1.0</version>
  <description>The Foxglove bridge and heli foxglove: every heli topic live in the Foxglove app on any machine (raw CDR with its ros2msg schema), the controller's and estimator's parameters tunable from it, and a layout for live runs and bags alike.</description>
  <maintainer email="heli@example.org">heli developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>heli_msgs</exec_depend>
  <exec_depend>heli_common</exec_depend>
  <exec_depend>heli_plant</exec_depend>
  <exec_depend>heli_bag</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-foxglove-sdk</exec_depend>
  <exec_depend>python3-psutil</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
