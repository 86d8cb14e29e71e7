std_msgs/Header header
uint32 shot_id
uint32 index
geometry_msgs/Point position
