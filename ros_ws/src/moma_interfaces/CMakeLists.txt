cmake_minimum_required(VERSION 3.8)
project(moma_interfaces)

find_package(ament_cmake REQUIRED)
find_package(std_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)

# The PyPI ROS wheels' exported CMake targets name the wheel builder's Python and NumPy headers
# (/opt/python/cp311-cp311/...), which do not exist here: point them at this interpreter's. No-op with a
# system ROS 2 install.
set(_wheel_python "/opt/python/cp311-cp311")
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_t ${_imported})
  get_target_property(_inc ${_t} INTERFACE_INCLUDE_DIRECTORIES)
  if(_inc AND "${_inc}" MATCHES "${_wheel_python}")
    string(REPLACE "${_wheel_python}/lib/python3.11/site-packages/numpy/_core/include" "${Python3_NumPy_INCLUDE_DIRS}" _inc "${_inc}")
    string(REPLACE "${_wheel_python}/include/python3.11" "${Python3_INCLUDE_DIRS}" _inc "${_inc}")
    set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_inc}")
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AgentObservation.msg"
  "msg/AgentAction.msg"
  "msg/EpisodeSummary.msg"
  "msg/ObjectiveVector.msg"
  DEPENDENCIES std_msgs)
ament_export_dependencies(rosidl_default_runtime)
ament_package()
