<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gear_dynamics_ros</name>
  <version>0.1.0</version>
  <description>
    Vibration analysis for double-helical planetary gearboxes: natural modes,
    dynamic mesh-force spectra and live resonance monitoring as a ROS 2 node.
  </description>
  <maintainer email="maintainers@example.com">gear_dynamics_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>gear_dynamics_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pint</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!--
    No rosdep keys exist for these Python dependencies; they are pip-installed
    (see requirements/python.txt and setup.py install_requires):
      mcap, rerun-sdk, rosbags
  -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
