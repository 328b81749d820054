# Part IV.3 (docs/estimation.md): y = [p, e] is NOT observable (rank 4): travel and travel rate
# never reach pitch or elevation in the linear model. This file is refused on
# purpose: `heli design` prints rank 4 and the unobservable states and exits
# non-zero; the observer node exits with status 2 naming travel and travel rate.
#
# Measurement noise: one encoder quantum's worth, q/sqrt(12); see part4_observer.yaml.
heli_scenario:
  ros__parameters:
    nodes: [heli_plant/sim, heli_estimator/estimator, heli_control/controller,
            heli_joystick/reference]
    mode: lockstep
    duration: 25.0
    description: "Part IV.3: y = [p, e], refused: travel and travel rate are unobservable"

# The sensors' white noise, read by the simulator (added to its quantized angles) and
# by the estimator (its Kalman filter's R = q^2/12 + noise_std^2): one value for both.
/**:
  ros__parameters:
    noise_std: [0.000443, 0.000443, 0.000221]

sim:
  ros__parameters:
    initial_state: [0.0, 0.0, -0.48, 0.0, 0.0, 0.0]
    noise_seed: 4

estimator:
  ros__parameters:
    measured: [pitch, elevation]
    fr: 8.0
    initial_estimate: [0.0, 0.0, -0.48, 0.0, 0.0, 0.0]

controller:
  ros__parameters:
    mode: lqr_integral
    state_source: estimate
    Q: [20.0, 25.0, 90.0, 30.0, 40.0]
    R: [1.0, 1.0]

reference:
  ros__parameters:
    profile:
      - "elevation_rate step 7.0 9.0 0.5"
      - "pitch step 14.0 17.0 0.15"
