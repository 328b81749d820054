# A rig file: one per physical rig, given to `heli up <scenario> --plant q8_usb --rig FILE`
# (docs/real-rig.md). This one is the lab's rig as config/helicopter.yaml describes it,
# wired to a Quanser Q8-USB; copy it per rig and change what differs on that rig.
#   heli up part3_lqr_integral --plant q8_usb --rig config/rig_q8usb.yaml --record run1
#   heli up part3_lqr_integral --plant emulated --record dry1   # no rig: the emulated board
# Every node of the run reads this file as its rig_file: the constants below `rig:` are
# those that differ from the base's (e.g. this rig's hover voltage, from `heli identify`).
base: helicopter.yaml           # the model's numbers; a relative path is from this file
rig: {}                         # e.g. {v_s0: 7.2}

# The bridge's parameters (`heli run heli_hardware bridge` lists them): the board and how the
# rig is wired to it.
hardware:
  board_type: q8_usb
  board_identifier: "0"
  # Channels as the rig is wired: encoders pitch, elevation, travel; motors front, back.
  encoder_channels: [0, 1, 2]
  analog_channels: [0, 1]
  counts_per_rev: [4096, 4096, 8192]
  # +1: the counts grow as the model's angle grows; -1 for an encoder that counts the
  # other way. Check them by hand before the first flight: heli rig check --rig FILE.
  encoder_signs: [1, 1, 1]
  rate_hz: 500.0
  clock: HARDWARE_CLOCK_0       # hardware-timed encoder task; 'software' to poll instead
  v_max: 5.0                    # V per motor, before the amplifier
  command_timeout: 0.1          # s without /heli/voltages -> 0 V on both motors
  fault_margin: 0.15            # rad beyond the stops = encoder fault -> 0 V, latched
  reset_encoders: true          # zero the encoders at start: the rig on its lower stop
  # The board's own watchdog: if the bridge stops reloading it for this long (crash,
  # SIGKILL, a hung USB link), the Q8-USB itself puts its analog outputs at 0 V
  # (with its digital outputs tristate, which the Q8-series needs for that).
  board_watchdog: 0.1
  watchdog_digital_channels: [0, 1, 2, 3, 4, 5, 6, 7]
