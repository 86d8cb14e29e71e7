std_msgs/Header header
uint32 shot_id
string hitter
