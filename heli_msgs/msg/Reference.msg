# What the pilot or a script asks of the controller. Each mode reads the fields it needs.
std_msgs/Header header
# Pitch reference p_c (rad): PD, LQR modes.
float64 pitch
# Elevation-rate reference e_dot_c (rad/s): LQR modes.
float64 elevation_rate
# Travel-rate reference lambda_dot_c (rad/s): travel-rate cascade.
float64 travel_rate
# Elevation reference e_c (rad): elevation PID of the monovariable modes.
float64 elevation
# The run this reference is meant for (the run_id of its plant's samples); 0: any run
# (a reference node started on its own). A controller drops a reference of another run.
uint32 run_id
