# The six states of the rig, x = [p, p_dot, e, e_dot, lambda, lambda_dot].
# Ground truth on /heli/state_true, an estimate on /heli/state_estimate.
std_msgs/Header header
# seq of the Measurement sample this state belongs to.
uint64 seq
float64 pitch
float64 pitch_rate
float64 elevation
float64 elevation_rate
float64 travel
float64 travel_rate
# run_id of the Measurement sample this state belongs to.
uint32 run_id
