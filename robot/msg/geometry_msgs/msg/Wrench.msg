# geometry_msgs/Wrench (ROS 1).
Vector3 force
Vector3 torque
