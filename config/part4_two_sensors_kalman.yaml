# Beyond the lab (issue 8): the Part IV.3 two-sensor case, y = [e, travel], with a
# Kalman filter instead of placed observer poles, and the Part IV.2 controller
# (LQR with integral action, Q = diag(20, 25, 90, 30, 40), R = I) on its estimates.
# The lab's tuning for two sensors (part4_two_sensors.yaml) could not hold the rig;
# this one holds the references (test/test_kalman.py).
#   heli design config/part4_two_sensors_kalman.yaml   # Kalman gain, covariances
#   heli up part4_two_sensors_kalman --record runs/kalman
#
# Measurement noise: one encoder quantum's worth, q/sqrt(12); see part4_observer.yaml.
heli_scenario:
  ros__parameters:
    nodes: [heli_plant/sim, heli_estimator/estimator, heli_control/controller,
            heli_joystick/reference]
    mode: lockstep
    duration: 30.0
    description: "Beyond the lab: y = [e, travel] with a Kalman filter, the Part IV.2 controller on its estimates"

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
    method: kalman
    measured: [elevation, travel]
    # Continuous white-noise intensities (the defaults, written out): accelerations on
    # the pitch, elevation and travel rates, (rad/s^2)^2 s; no input-voltage noise.
    process_noise: [0.0, 1.0e-6, 0.0, 1.0e-5, 0.0, 1.0e-5]
    input_noise: [0.0, 0.0]
    # Empty: the sensors' error variance, q^2/12 + noise_std^2 per measured angle
    # (3.92e-7 rad^2 elevation, 9.79e-8 rad^2 travel): the simulator's own noise model.
    measurement_noise: []
    initial_estimate: [0.0, 0.0, -0.48, 0.0, 0.0, 0.0]

controller:
  ros__parameters:
    mode: lqr_integral
    state_source: estimate
    Q: [20.0, 25.0, 90.0, 30.0, 40.0]
    R: [1.0, 1.0]
    # On estimates the climb overshoots more: with the default T_t = 2 s the rig ends
    # on the upper stop, and any longer T_t than 0.05 s hurts the pitch step (0.3 s:
    # 35 % overshoot); 0.05 s keeps it 0.28 rad below (docs/control.md "Anti-windup").
    anti_windup_time: 0.05

reference:
  ros__parameters:
    profile:
      - "elevation_rate step 7.0 9.0 0.5"
      - "pitch step 14.0 17.0 0.15"
