# Part II.1 pitch PD (w0 = 2.5 rad/s, zeta = 1), elevation PID: the bounds a design must keep.
# Every bound is an upper bound: the lab design's own value (in the comment) + 25 %,
# two significant digits rounded up, at least the floors docs/grading.md gives.
part: "II.1 pitch PD (w0 = 2.5 rad/s, zeta = 1), elevation PID"
scenario: part2_pd
steps:
  - reference: pitch
    at: 6
    rise_time: 1.7       # lab 1.334 s
    overshoot_pct: 2         # lab 0.07901 %
    settling_time: 2.9       # lab 2.262 s
    steady_state_error: 0.005     # lab 0.0009053
  - reference: pitch
    at: 10
    rise_time: 1.5       # lab 1.173 s
    overshoot_pct: 2         # lab 0.4091 %
    settling_time: 2.3       # lab 1.778 s
    steady_state_error: 0.0064    # lab 0.00508
  - reference: pitch
    at: 12
    rise_time: 1.7       # lab 1.335 s
    overshoot_pct: 2         # lab 0.0741 %
    settling_time: 2.9       # lab 2.26 s
    steady_state_error: 0.005     # lab 0.0009054
  - reference: pitch
    at: 16
    rise_time: 1.7       # lab 1.341 s
    overshoot_pct: 2         # lab 0.04772 %
    settling_time: 2.9       # lab 2.302 s
    steady_state_error: 0.005     # lab 0.0007613
run:
  saturated_s: 0.1       # lab 0 s
  time_on_stop_s: 0         # lab 0 s
  fallback_s: 0         # lab 0 s
