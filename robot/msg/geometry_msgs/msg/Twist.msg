# geometry_msgs/Twist (ROS 1).
Vector3 linear
Vector3 angular
