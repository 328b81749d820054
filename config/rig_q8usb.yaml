# The real rig: the hardware bridge on a Quanser Q8-USB in the simulator's place, and
# the controller flying it (Part III.3, LQR with integral action, holding the rig).
#   heli up rig_q8usb                      # bridge + controller, realtime
#   heli run heli_hardware bridge --ros-args --params-file config/rig_q8usb.yaml
#   ... -p board_type:=emulated            # the same, on the emulated board (no rig)
# Needs Quanser's Python HIL SDK (README, "Flying the real rig"). Start with the rig at rest
# on its lower elevation stop, head level: the encoders are zeroed there.
heli_scenario:
  ros__parameters:
    nodes: [heli_hardware/bridge, heli_control/controller]
    mode: realtime
    duration: 60.0
    description: "The real rig (Q8-USB bridge) held by LQR with integral action"

bridge:
  ros__parameters:
    board_type: q8_usb
    board_identifier: "0"
    # Channels as the rig is wired: encoders pitch, elevation, travel; motors front, back.
    encoder_channels: [0, 1, 2]
    analog_channels: [0, 1]
    counts_per_rev: [4096, 4096, 8192]
    # +1: the counts grow as the model's angle grows; -1 for an encoder that counts the
    # other way. Check each by hand before the first flight (README, "Flying the real rig").
    encoder_signs: [1, 1, 1]
    elevation_offset: -0.54     # rad at count 0: the bar on its lower stop (docs/model.md)
    rate_hz: 500.0
    clock: HARDWARE_CLOCK_0     # hardware-timed encoder task; 'software' to poll instead
    v_max: 5.0                  # V per motor, before the amplifier
    command_timeout: 0.1        # s without /heli/voltages -> 0 V on both motors
    fault_margin: 0.15          # rad beyond the stops = encoder fault -> 0 V, latched
    reset_encoders: true
    # The board's own watchdog: if the bridge stops reloading it for this long (crash,
    # SIGKILL, a hung USB link), the Q8-USB itself puts its analog outputs at 0 V
    # (with its digital outputs tristate, which the Q8-series needs for that).
    board_watchdog: 0.1
    watchdog_digital_channels: [0, 1, 2, 3, 4, 5, 6, 7]

controller:
  ros__parameters:
    mode: lqr_integral
    Q: [90.0, 25.0, 90.0, 50.0, 40.0]
    R: [1.0, 1.0]
