<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>khepera_learning</name>
  <version>0.1.0</version>
  <description>Learning core shared by the chapter 3, 4 and 5 work: feed-forward nets with back-propagation, Echo State Networks with a linear-regression readout, MPL, CMA-ES and sep-CMA-ES (pycma), model files (.npz, no pickle), and a campaign runner with checkpoints, resume and pluggable execution backends.</description>
  <maintainer email="dev@khepera-stack.invalid">Khepera stack developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>khepera_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-cma-pip</exec_depend>
  <exec_depend>python3-threadpoolctl-pip</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
