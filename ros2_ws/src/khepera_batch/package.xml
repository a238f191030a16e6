<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>khepera_batch</name>
  <version>0.1.0</version>
  <description>The batch simulation engine: B Khepera II robots with the pymunk simulator's model, noise streams and step order, their controllers (feed-forward nets, ESNs, NEAT nets) and fitness in one numba loop, for evolution. No ROS.</description>
  <maintainer email="dev@khepera-stack.invalid">Khepera stack developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>khepera_common</exec_depend>
  <exec_depend>khepera_learning</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba-pip</exec_depend>
  <exec_depend>python3-neat-python-pip</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
