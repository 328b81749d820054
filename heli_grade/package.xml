<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_grade</name>
  <version>0.1.0</version>
  <description>Grading: the lab's specs (bounds on each reference step, the estimation error and the run) and heli check, which flies a design offline or reads a recorded run and judges it against them.</description>
  <maintainer email="heli@example.org">heli developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>heli_common</exec_depend>
  <exec_depend>heli_plant</exec_depend>
  <exec_depend>heli_bag</exec_depend>
  <exec_depend>heli_record</exec_depend>
  <exec_depend>heli_analysis</exec_depend>
  <exec_depend>heli_offline</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-threadpoolctl</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
