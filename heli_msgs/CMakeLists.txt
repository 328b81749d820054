# Interfaces of the heli package set, generated with rosidl.
cmake_minimum_required(VERSION 3.16)
project(heli_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
# What rosidl adds to a service's generated Event message; found here, before the
# targets are repointed below, so that its targets are repointed too.
find_package(service_msgs REQUIRED)

# Known wart of the PyPI ROS wheels: their exported *__rosidl_generator_py targets
# name the include directory of the interpreter the wheels were built with
# (/opt/python/cp3XX-cp3XX/...). Repoint them at the interpreter that builds us.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
get_property(_heli_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _heli_imported)
  if(_target MATCHES "__rosidl_generator_py$")
    set_property(TARGET ${_target} PROPERTY INTERFACE_INCLUDE_DIRECTORIES
      "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Matrix.msg"
  "msg/Measurement.msg"
  "msg/State.msg"
  "msg/Reference.msg"
  "msg/Voltages.msg"
  "msg/ControllerStatus.msg"
  "msg/EstimatorStatus.msg"
  "msg/LoopDelay.msg"
  "srv/RecorderStatus.srv"
  DEPENDENCIES std_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
