<?xml version="1.0"?>
<!-- tf2_msgs/msg/TFMessage alone, generated here because no tf2_msgs wheel exists for the ROS 2
     Jazzy wheels. The definition is the upstream one (ros2/geometry2, BSD-3-Clause), so the type
     hash is the stock RIHS01_e369d0f0... and real tf2_ros broadcasters match it. -->
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.0</version>
  <description>tf2_msgs/TFMessage (the /tf and /tf_static message), built for cloud2grid's ROS 2 node</description>
  <maintainer email="cloud2grid@users.noreply.github.com">cloud2grid developers</maintainer>
  <license>BSD-3-Clause</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export><build_type>ament_cmake</build_type></export>
</package>
