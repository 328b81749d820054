# Part IV.3 two sensors, y = [e, travel]: the bounds a design must keep.
# Every bound is an upper bound: the lab design's own value (in the comment) + 25 %,
# two significant digits rounded up, at least the floors docs/grading.md gives.
part: "IV.3 two sensors, y = [e, travel]"
scenario: part4_two_sensors_kalman
duration: 25.0
steps:
  - reference: elevation_rate
    at: 7
    rise_time: 1.8       # lab 1.434 s
    overshoot_pct: 2         # lab 1.083 %
    settling_time: 2.4       # lab 1.862 s
    steady_state_error: 0.13      # lab 0.09744
    sink_back: 0.24      # lab 0.189 rad
  - reference: elevation_rate
    at: 9
    rise_time: 1.2       # lab 0.9245 s
    overshoot_pct: 21        # lab 16.2 %
    settling_time: 11        # lab 8.74 s
    steady_state_error: 0.005     # lab 0.0006793
  - reference: pitch
    at: 14
    rise_time: 1.4       # lab 1.091 s
    overshoot_pct: 5.8       # lab 4.577 %
    settling_time: 3.4       # lab 2.71 s
    steady_state_error: 0.04      # lab 0.03149
  - reference: pitch
    at: 17
    rise_time: 1.2       # lab 0.8825 s
    overshoot_pct: 28        # lab 22.01 %
    settling_time: 6.6       # lab 5.276 s
    steady_state_error: 0.005     # lab 0.0007053
run:
  saturated_s: 0.21      # lab 0.162 s
  time_on_stop_s: 0         # lab 0 s
  fallback_s: 0         # lab 0 s
estimation:
  after: 2.0
  rms:
    pitch: 0.0012    # lab 0.0008967
    pitch_rate: 0.00032   # lab 0.0002486
    elevation: 0.00044   # lab 0.0003487
    elevation_rate: 0.0046    # lab 0.00364
    travel: 0.00018   # lab 0.0001435
    travel_rate: 0.00092   # lab 0.0007351
