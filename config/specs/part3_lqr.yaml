# Part III.2 LQR, Q = diag(90, 25, 90), R = I: the bounds a design must keep.
# Every bound is an upper bound: the lab design's own value (in the comment) + 25 %,
# two significant digits rounded up, at least the floors docs/grading.md gives.
part: "III.2 LQR, Q = diag(90, 25, 90), R = I"
scenario: part3_lqr
steps:
  - reference: elevation_rate
    at: 7
    rise_time: 1.9       # lab 1.449 s
    overshoot_pct: 2         # lab 1.223 %
    settling_time: 2.4       # lab 1.87 s
    steady_state_error: 0.091     # lab 0.07269
    sink_back: 0.01      # lab 3.382e-06 rad
  - reference: pitch
    at: 16
    rise_time: 1.7       # lab 1.297 s
    overshoot_pct: 2         # lab 0.01177 %
    settling_time: 2.8       # lab 2.176 s
    steady_state_error: 0.005     # lab 0.001273
  - reference: pitch
    at: 19
    rise_time: 1.7       # lab 1.307 s
    overshoot_pct: 2         # lab 0.02595 %
    settling_time: 2.8       # lab 2.226 s
    steady_state_error: 0.005     # lab 0.0007602
run:
  saturated_s: 0.47      # lab 0.376 s
  time_on_stop_s: 16        # lab 15.06 s
  fallback_s: 0         # lab 0 s
