# Part II.2 travel-rate P (K_rp = -0.5) around the pitch PD: the bounds a design must keep.
# Every bound is an upper bound: the lab design's own value (in the comment) + 25 %,
# two significant digits rounded up, at least the floors docs/grading.md gives.
part: "II.2 travel-rate P (K_rp = -0.5) around the pitch PD"
scenario: part2_travel_rate
steps:
  - reference: travel_rate
    at: 5
    rise_time: 6.5       # lab 5.15 s
    overshoot_pct: 2         # lab 0.05792 %
    settling_time: 12        # lab 9.566 s
    steady_state_error: 0.005     # lab 8.402e-05
  - reference: travel_rate
    at: 20
    rise_time: 6.2       # lab 4.956 s
    overshoot_pct: 2         # lab 0.2371 %
    settling_time: 11        # lab 8.29 s
    steady_state_error: 0.0069    # lab 0.005519
run:
  saturated_s: 0.1       # lab 0 s
  time_on_stop_s: 0         # lab 0 s
  fallback_s: 0         # lab 0 s
