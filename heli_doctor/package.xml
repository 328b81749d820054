<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_doctor</name>
  <version>0.1.0</version>
  <description>heli doctor: checks this machine for a lab run (discovery, shared memory, CPUs, real time, a calibration loop, the rig's board: SDK, watchdog, clock; joystick, display).</description>
  <maintainer email="heli@example.org">heli developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>heli_common</exec_depend>
  <exec_depend>heli_plant</exec_depend>
  <exec_depend>heli_hardware</exec_depend>
  <exec_depend>heli_bringup</exec_depend>
  <exec_depend>heli_bench</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
