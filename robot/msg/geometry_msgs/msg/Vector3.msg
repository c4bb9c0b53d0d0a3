# geometry_msgs/Vector3 (ROS 1).
float64 x
float64 y
float64 z
