# The estimator in force, published on every change.
std_msgs/Header header
# luenberger or kalman
string method
# Measured channels, a subset of pitch, elevation, travel.
string[] measured
Matrix l
float64[] poles_real
float64[] poles_imag
int32 observability_rank
string[] unobservable
# Kalman filter only: process and measurement noise covariances.
Matrix q
Matrix r
