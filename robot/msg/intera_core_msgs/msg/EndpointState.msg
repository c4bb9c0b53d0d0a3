# intera_core_msgs/EndpointState (Intera 5): the arm's endpoint (right_hand) in the base frame, on
# /robot/limb/right/endpoint_state.
Header               header
geometry_msgs/Pose   pose
geometry_msgs/Twist  twist
geometry_msgs/Wrench wrench
bool                 valid
