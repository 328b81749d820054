# Part III.3 (docs/control.md): LQR with integral action, gamma_dot = p - p_c,
# zeta_dot = e_dot - e_dot_c, LQR on the augmented state [p, p_dot, e_dot, gamma, zeta]
# with Q = diag(90, 25, 90, 50, 40), R = I; the reference fed forward through the
# proportional columns, P = [[K11, K13], [K21, K23]].
#   heli design config/part3_lqr_integral.yaml   # K (2x5), P, poles, rank 5
#   heli up part3_lqr_integral
# Same references as part3_lqr: the lab's elevation-rate step (0.5 rad/s, 7-9 s) from
# the lower stop, held 7 s, then a pitch step (0.2 rad, 16-19 s) held 6 s after. The
# step saturates the motors (+-5 V each); back-calculation anti-windup with T_t = 2 s
# (chosen by measurement, docs/control.md "Anti-windup") lets the rig reach 0.52 rad/s
# by the step's end; it turns back 0.013 rad short of the upper stop and sinks back
# 0.035 rad while the integrators unwind (T_t = 0.05 s: 0.40 rad/s and 0.28 rad; with
# anti_windup: none the wound-up integrator holds it on the upper stop).
heli_scenario:
  ros__parameters:
    nodes: [heli_plant/sim, heli_control/controller, heli_joystick/reference]
    mode: lockstep
    duration: 25.0
    description: "Part III.3: LQR with integral action, Q = diag(90, 25, 90, 50, 40), R = I; elevation-rate step 0.5 rad/s 7-9 s, pitch step 0.2 rad 16-19 s"

sim:
  ros__parameters:
    initial_state: [0.0, 0.0, -0.48, 0.0, 0.0, 0.0]

controller:
  ros__parameters:
    mode: lqr_integral
    Q: [90.0, 25.0, 90.0, 50.0, 40.0]
    R: [1.0, 1.0]
    anti_windup: back_calculation
    anti_windup_time: 2.0

reference:
  ros__parameters:
    profile:
      - "elevation_rate step 7.0 9.0 0.5"
      - "pitch step 16.0 19.0 0.2"
