# Part IV.2 (docs/estimation.md): LQR with integral action on the *estimated* states of a
# Luenberger observer measuring y = [p, e, travel], observer poles on the lab's arc
# (fr = 8 times the largest closed-loop pole of the controller, spread pi/8).
#   heli design config/part4_observer.yaml     # L, poles, rank, predicted estimate noise
#   heli up part4_observer                     # the scenario below
#
# Measurement noise (noise_std, in the /** section below): one encoder quantum's worth.
# The encoders are counters: their only error is quantization, uniform over one count
# q, std q/sqrt(12) (pitch, elevation: q = 2 pi/4096 rad -> 4.43e-4 rad; travel:
# q = 2 pi/8192 rad -> 2.21e-4 rad). The simulator already quantizes, but on a slowly
# moving angle that error is a deterministic staircase, not noise; white noise of the
# same std on top gives the observer noise of the rig's size while keeping the
# staircase. The total error then has variance q^2/12 + noise_std^2 = q^2/6 per angle
# (heli_plant.encoder), the model the simulator and the Kalman filter share.
heli_scenario:
  ros__parameters:
    nodes: [heli_plant/sim, heli_estimator/estimator, heli_control/controller,
            heli_joystick/reference]
    mode: lockstep
    duration: 25.0
    description: "Part IV.2: LQR with integral action on observer estimates, y = [p, e, travel], fr = 8"

# The sensors' white noise, read by the simulator (added to its quantized angles) and
# by the estimator (its Kalman filter's R = q^2/12 + noise_std^2): one value for both.
/**:
  ros__parameters:
    noise_std: [0.000443, 0.000443, 0.000221]

sim:
  ros__parameters:
    # At rest on the lower elevation stop, as the real rig before take-off.
    initial_state: [0.0, 0.0, -0.48, 0.0, 0.0, 0.0]
    noise_seed: 4

estimator:
  ros__parameters:
    measured: [pitch, elevation, travel]
    fr: 8.0
    spread: 0.39269908169872414   # pi/8: six poles at steps of pi/20
    # Empty controller_poles: follow /heli/controller/status (the controller in use).
    initial_estimate: [0.0, 0.0, -0.48, 0.0, 0.0, 0.0]

controller:
  ros__parameters:
    mode: lqr_integral
    state_source: estimate
    Q: [20.0, 25.0, 90.0, 30.0, 40.0]
    R: [1.0, 1.0]
    # On estimates the climb overshoots more: with the default T_t = 2 s the rig ends
    # on the upper stop; 0.5 s keeps it 0.12 rad below (docs/control.md "Anti-windup").
    anti_windup_time: 0.5

reference:
  ros__parameters:
    profile:
      - "elevation_rate step 7.0 9.0 0.5"
      - "pitch step 14.0 17.0 0.15"
