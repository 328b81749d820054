# One sample of the rig's sensors, as the plant (simulator or hardware bridge) saw it.
# header.stamp is the sample time. Angles in rad, rates in rad/s, voltages in V.
std_msgs/Header header
# Sample counter, from 0 at start.
uint64 seq
float64 pitch
float64 elevation
float64 travel
# Rates from the rig's filtered derivative 50 s / (s + 50) of the encoder angles.
float64 pitch_rate
float64 elevation_rate
float64 travel_rate
# Motor voltages actually applied over the last sample, after saturation.
float64 v_f
float64 v_b
# The run this sample belongs to: the plant's run id, never 0 (docs/safety.md). The
# plant takes only voltages that carry it back.
uint32 run_id
