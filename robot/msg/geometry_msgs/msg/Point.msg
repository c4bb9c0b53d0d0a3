# geometry_msgs/Point (ROS 1).
float64 x
float64 y
float64 z
