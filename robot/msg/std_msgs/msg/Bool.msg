# std_msgs/Bool (ROS 1): Intera's enable command on /robot/set_super_enable.
bool data
