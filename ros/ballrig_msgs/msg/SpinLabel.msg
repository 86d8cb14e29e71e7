std_msgs/Header header
uint32 shot_id
geometry_msgs/Vector3 spin
string source
