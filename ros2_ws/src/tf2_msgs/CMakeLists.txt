# tf2_msgs/msg/TFMessage for machines where tf2_msgs is not installed (the ROS 2 wheels on
# the package index have no tf2_msgs). Same package name, type name and definition as
# upstream (ros2/geometry2, jazzy), so the type hash (RIHS01) is the same and tools that
# know tf2_msgs (Foxglove, rosbags, mcap readers) read /tf as usual. Where an underlay
# already has tf2_msgs, nothing is generated and that one is used.
cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)

set(_underlay_tf2_msgs "")
string(REPLACE ":" ";" _prefixes "$ENV{AMENT_PREFIX_PATH}")
foreach(_prefix ${_prefixes})
  if(NOT _prefix STREQUAL "${CMAKE_INSTALL_PREFIX}" AND EXISTS "${_prefix}/share/tf2_msgs/msg/TFMessage.msg")
    set(_underlay_tf2_msgs "${_prefix}")
  endif()
endforeach()

if(_underlay_tf2_msgs)
  message(STATUS "tf2_msgs is installed in ${_underlay_tf2_msgs}: using it, generating nothing")
else()
  find_package(rosidl_default_generators REQUIRED)
  find_package(geometry_msgs REQUIRED)
  rosidl_generate_interfaces(${PROJECT_NAME}
    "msg/TFMessage.msg"
    DEPENDENCIES geometry_msgs
  )
  ament_export_dependencies(rosidl_default_runtime)
endif()

ament_package()
