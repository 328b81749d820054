# Part III.3 LQR with integral action and anti-windup: the bounds a design must keep.
# Every bound is an upper bound: the lab design's own value (in the comment) + 25 %,
# two significant digits rounded up, at least the floors docs/grading.md gives.
part: "III.3 LQR with integral action and anti-windup"
scenario: part3_lqr_integral
steps:
  - reference: elevation_rate
    at: 7
    rise_time: 1.8       # lab 1.36 s
    overshoot_pct: 2         # lab 0.8473 %
    settling_time: 2.3       # lab 1.84 s
    steady_state_error: 0.023     # lab 0.01819
    sink_back: 0.044     # lab 0.03493 rad
  - reference: elevation_rate
    at: 9
    rise_time: 2         # lab 1.527 s
    overshoot_pct: 3.5       # lab 2.76 %
    settling_time: 14        # lab 10.44 s
    steady_state_error: 0.005     # lab 0.0005245
  - reference: pitch
    at: 16
    rise_time: 1.1       # lab 0.8367 s
    overshoot_pct: 8.4       # lab 6.693 %
    settling_time: 3.4       # lab 2.666 s
    steady_state_error: 0.034     # lab 0.02647
  - reference: pitch
    at: 19
    rise_time: 0.96      # lab 0.7629 s
    overshoot_pct: 19        # lab 14.41 %
    settling_time: 5.7       # lab 4.558 s
    steady_state_error: 0.005     # lab 0.002684
run:
  saturated_s: 1.1       # lab 0.872 s
  time_on_stop_s: 0         # lab 0 s
  fallback_s: 0         # lab 0 s
