<?xml version="1.0"?>
<package format="2">
  <name>geometry_msgs</name>
  <version>0.0.0</version>
  <description>geometry_msgs message definitions used by rpx-robot (ROS 1)</description>
  <maintainer email="rpx@example.invalid">rpx</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>catkin</buildtool_depend>
</package>
