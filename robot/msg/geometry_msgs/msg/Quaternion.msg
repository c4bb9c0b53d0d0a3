# geometry_msgs/Quaternion (ROS 1).
float64 x
float64 y
float64 z
float64 w
