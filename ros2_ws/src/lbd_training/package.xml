<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lbd_training</name>
  <version>0.1.0</version>
  <description>Offline training and evaluation of controllers from demonstration bags (thesis chapter 4): datasets, ESN/ResN/NN/MPL fits, closed-loop evaluation in simulation, the scripted teachers.</description>
  <maintainer email="dev@khepera-stack.invalid">Khepera stack developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>khepera_msgs</exec_depend>
  <exec_depend>khepera_common</exec_depend>
  <exec_depend>lbd_recorder</exec_depend>
  <exec_depend>khepera_sim</exec_depend>
  <exec_depend>khepera_batch</exec_depend>
  <exec_depend>khepera_learning</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
