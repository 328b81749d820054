# A realtime plant's loop delay over its run so far: each sample's publication to the
# first answer to it. Published by the realtime simulator and the hardware bridge once a
# second and at shutdown.
std_msgs/Header header
# The run these figures are of.
uint32 run_id
# Samples since the first answered, and how many of them were answered.
uint64 samples
uint64 answered
# Fraction of the samples answered within one sample time (before the next sample).
float64 deadline_met
# The delay's median, 99th percentile and largest value, s (NaN before any answer).
float64 p50
float64 p99
float64 max
