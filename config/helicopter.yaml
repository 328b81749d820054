# The rig of this lab (docs/model.md): the one place its numbers are typed.
# Read by heli_plant.model.load_rig(); every other module takes them from there.
rig:
  g: 9.81                 # m/s^2
  l_c: 0.46               # m, elevation axis to counterweight
  l_h: 0.66               # m, elevation axis to helicopter head
  l_p: 0.175              # m, pitch axis to each motor
  m_c: 1.92               # kg, counterweight
  m_p: 0.72               # kg, each motor
  v_s0: 6.6               # V, measured voltage sum that holds the rig level
  v_max: 5.0              # V, saturation of each motor voltage before the amplifier
  pitch_limits_deg: [-32.0, 32.0]         # mechanical stops
  elevation_limits_deg: [-27.5, 36.0]
  counts_per_rev: [4096, 4096, 8192]      # encoders: pitch, elevation, travel
  elevation_offset: -0.54                 # rad, encoder zero (lower stop) to horizontal bar
  rate_filter_bandwidth: 50.0             # rad/s, rates are 50 s / (s + 50) of the angles
  sample_time: 0.002                      # s, 500 Hz as on the rig
  joystick_sample_time: 0.01              # s, the rig reads the joystick at 100 Hz
  # Dynamics the lab's model leaves out, off here (docs/model.md, "Unmodeled dynamics").
  friction: [0.0, 0.0, 0.0]               # N m s/rad, viscous: pitch, elevation, travel
  motor_time_constant: 0.0                # s, first-order lag of each motor
  delay_samples: 0                        # samples, command to motors
