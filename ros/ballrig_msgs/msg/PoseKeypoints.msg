# One person in one pose frame, AlphaPose keypoint order.
std_msgs/Header header
string layout
int32 track_id
float32 box_score
float32[] x
float32[] y
float32[] score
