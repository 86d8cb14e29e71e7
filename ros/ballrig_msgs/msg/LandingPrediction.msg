# A tracker's statement of the next two landings, after one detection.
std_msgs/Header header
uint32 shot_id
uint8 bounces_seen
bool has_first
bool first_observed
geometry_msgs/Point first
builtin_interfaces/Time first_time
bool has_second
bool second_observed
geometry_msgs/Point second
builtin_interfaces/Time second_time
