# Part IV.3 (docs/estimation.md): fewer sensors. y = [e, travel] still makes the model observable
# (rank 6), but the pitch is then reconstructed from travel, lam'' = K3 p: the
# observer differentiates the noisy travel twice. The lab's tuning against that:
# a slower controller (Q = diag(3, 3, 90, 0.01, 0.01), R = 250 I), fr = 8, and the
# first and last arc poles moved to -1.5 +- 0.25j. `heli design` prints the estimate
# noise this observer passes on (estimate_noise_std); with the fast Part IV.2 poles
# the pitch estimate's noise is three orders of magnitude larger than with a pitch
# encoder (test/test_estimation.py measures it).
#
# Measurement noise: one encoder quantum's worth, q/sqrt(12); see part4_observer.yaml.
heli_scenario:
  ros__parameters:
    nodes: [heli_plant/sim, heli_estimator/estimator, heli_control/controller,
            heli_joystick/reference]
    mode: lockstep
    duration: 25.0
    description: "Part IV.3: y = [e, travel], lab's slow tuning and moved observer poles"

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
    measured: [elevation, travel]
    fr: 8.0
    spread: 0.39269908169872414   # pi/8
    # [index, re, im]: arc poles 0 and 5 (the outer pair) to -1.5 +- 0.25j.
    pole_overrides: [0.0, -1.5, 0.25, 5.0, -1.5, -0.25]
    initial_estimate: [0.0, 0.0, -0.48, 0.0, 0.0, 0.0]

controller:
  ros__parameters:
    mode: lqr_integral
    state_source: estimate
    Q: [3.0, 3.0, 90.0, 0.01, 0.01]
    R: [250.0, 250.0]

reference:
  ros__parameters:
    profile:
      - "elevation_rate step 7.0 9.0 0.5"
      - "pitch step 14.0 17.0 0.15"
