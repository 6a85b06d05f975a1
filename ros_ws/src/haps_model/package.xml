<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>haps_model</name>
  <version>0.1.0</version>
  <description>The HAPs-SAR system model of the paper: parameters, atmosphere, geometry, coverage, SAR data rate and SNR, link budget, propulsion, solar harvest, battery and constraint evaluation (ROS-free).</description>
  <maintainer email="haps-sar@example.org">HAPs-SAR team</maintainer>
  <license>Apache-2.0</license>


  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
