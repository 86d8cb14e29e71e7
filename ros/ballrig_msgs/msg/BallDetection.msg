# One ball candidate in one camera frame.
std_msgs/Header header
uint32 frame
float64 u
float64 v
float32 radius
float32 confidence
