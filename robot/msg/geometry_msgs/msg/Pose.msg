# geometry_msgs/Pose (ROS 1).
Point position
Quaternion orientation
