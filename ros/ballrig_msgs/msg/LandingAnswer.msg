# What a tracker under test publishes over ROS 2 after each detection it
# used (docs/protocol.md, "ROS 2"). header: the newest detection used, its
# stamp and frame_id exactly as received.
std_msgs/Header header
# 1 first landing known, 2 first observed, 4 second known, 8 second observed, 16 no track
uint8 flags
uint8 bounces_seen
# The time of the state below, on the session's axis.
builtin_interfaces/Time estimate_stamp
geometry_msgs/Point position
geometry_msgs/Vector3 velocity
# rad/s, world frame
geometry_msgs/Vector3 spin
# Zeros unless flag 1.
geometry_msgs/Point first_landing
builtin_interfaces/Time first_landing_stamp
# Zeros unless flag 4.
geometry_msgs/Point second_landing
builtin_interfaces/Time second_landing_stamp
