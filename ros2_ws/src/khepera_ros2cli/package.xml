<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>khepera_ros2cli</name>
  <version>0.1.0</version>
  <description>The ros2 command line verbs a user reaches for first (topic, node, param, service, interface, bag, launch of a bring-up YAML) on rclpy, where ros2cli is not installable; and the bring-up command.</description>
  <maintainer email="dev@khepera-stack.invalid">Khepera stack developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>khepera_common</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
