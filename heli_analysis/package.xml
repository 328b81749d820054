<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_analysis</name>
  <version>0.1.0</version>
  <description>The lab's figures and numbers from bags and params files, without rclpy: heli analyze, heli design, heli estimate-noise, heli export, heli identify, heli report, step metrics.</description>
  <maintainer email="heli@example.org">heli developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>heli_common</exec_depend>
  <exec_depend>heli_plant</exec_depend>
  <exec_depend>heli_control</exec_depend>
  <exec_depend>heli_estimator</exec_depend>
  <exec_depend>heli_bag</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-control</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-pandas</exec_depend>
  <exec_depend>python3-pyarrow</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
