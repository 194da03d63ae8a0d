cmake_minimum_required(VERSION 3.8)
project(moma_interfaces)

find_package(ament_cmake REQUIRED)
find_package(std_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)

include(${CMAKE_CURRENT_SOURCE_DIR}/cmake/pypi_wheel_fixes.cmake)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AgentObservation.msg"
  "msg/AgentAction.msg"
  "msg/EpisodeSummary.msg"
  "msg/ObjectiveVector.msg"
  "msg/PolicyWeights.msg"
  DEPENDENCIES std_msgs)
ament_export_dependencies(rosidl_default_runtime)
ament_package()
