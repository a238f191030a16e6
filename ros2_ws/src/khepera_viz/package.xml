<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>khepera_viz</name>
  <version>0.1.0</version>
  <description>Live views of the Khepera II stack: chosen ROS 2 topics served over the Foxglove WebSocket protocol (foxglove-sdk) with their ROS 2 schemas.</description>
  <maintainer email="dev@khepera-stack.invalid">Khepera stack developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>khepera_common</exec_depend>
  <exec_depend>khepera_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <exec_depend>python3-websockets-pip</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
