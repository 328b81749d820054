<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>heli_offline</name>
  <version>0.1.0</version>
  <description>The nodes' logic without the middleware: heli sim (a lockstep scenario in one Python loop, the same bag as the node graph's) and heli sweep (design exploration over hundreds of designs, vectorized or on a Dask cluster).</description>
  <maintainer email="heli@example.org">heli developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>heli_common</exec_depend>
  <exec_depend>heli_plant</exec_depend>
  <exec_depend>heli_control</exec_depend>
  <exec_depend>heli_estimator</exec_depend>
  <exec_depend>heli_joystick</exec_depend>
  <exec_depend>heli_record</exec_depend>
  <exec_depend>heli_analysis</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-pandas</exec_depend>
  <exec_depend>python3-pyarrow</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-threadpoolctl</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
