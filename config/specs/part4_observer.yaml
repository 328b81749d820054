# Part IV.2 LQR-I on a Luenberger observer, y = [p, e, travel]: the bounds a design must keep.
# Every bound is an upper bound: the lab design's own value (in the comment) + 25 %,
# two significant digits rounded up, at least the floors docs/grading.md gives.
part: "IV.2 LQR-I on a Luenberger observer, y = [p, e, travel]"
scenario: part4_observer
steps:
  - reference: elevation_rate
    at: 7
    rise_time: 1.8       # lab 1.372 s
    overshoot_pct: 2         # lab 0.8993 %
    settling_time: 2.4       # lab 1.848 s
    steady_state_error: 0.041     # lab 0.03226
    sink_back: 0.082     # lab 0.06482 rad
  - reference: elevation_rate
    at: 9
    rise_time: 1.6       # lab 1.219 s
    overshoot_pct: 9         # lab 7.187 %
    settling_time: 12        # lab 9.118 s
    steady_state_error: 0.0093    # lab 0.007369
  - reference: pitch
    at: 14
    rise_time: 1.4       # lab 1.095 s
    overshoot_pct: 5.3       # lab 4.225 %
    settling_time: 3.4       # lab 2.69 s
    steady_state_error: 0.041     # lab 0.03218
  - reference: pitch
    at: 17
    rise_time: 1.2       # lab 0.8966 s
    overshoot_pct: 27        # lab 21.05 %
    settling_time: 6.7       # lab 5.334 s
    steady_state_error: 0.005     # lab 0.000727
run:
  saturated_s: 0.75      # lab 0.596 s
  time_on_stop_s: 0         # lab 0 s
  fallback_s: 0         # lab 0 s
estimation:
  after: 2.0
  rms:
    pitch: 0.00061   # lab 0.0004852
    pitch_rate: 0.0041    # lab 0.003266
    elevation: 0.00044   # lab 0.0003453
    elevation_rate: 0.007     # lab 0.005529
    travel: 0.00023   # lab 0.0001795
    travel_rate: 0.0026    # lab 0.002002
