"""The joystick package's plain modules: the rig's dead zone and gain, teleop mappings,
profile parsing and sampling, terminal keys, and the device state built from
recorded events (no ROS)."""

import math

import pytest

from heli_joystick import device as dev
from heli_joystick.keys import KeyDecoder, apply_key
from heli_joystick.mapping import (
    DEAD_ZONE_GAIN,
    AxisMap,
    ManualMapping,
    ReferenceMapping,
    Shaping,
    dead_zone,
)
from heli_joystick.profile import ProfileError, parse_profile, sample_times_ns

NS = 1_000_000_000


# -- dead zone and gain ------------------------------------------------------------------

@pytest.mark.parametrize("a", [0.0, 0.05, -0.05, 0.1, -0.1])
def test_inside_the_dead_zone_the_stick_reads_zero(a):
    assert dead_zone(a) == 0.0


@pytest.mark.parametrize("a, expected", [(0.55, 0.5), (-0.55, -0.5), (1.0, 1.0), (-1.0, -1.0),
                                         (0.19, 0.1), (2.0, 1.0)])
def test_outside_the_dead_zone_the_gain_10_9_maps_the_live_travel_onto_0_to_1(a, expected):
    assert dead_zone(a) == pytest.approx(expected)


def test_the_shaped_stick_has_no_jump_at_the_edge_of_the_dead_zone():
    assert dead_zone(0.1 + 1e-9) == pytest.approx(0.0, abs=1e-8)
    assert DEAD_ZONE_GAIN == pytest.approx(10 / 9)


def test_an_axis_map_scales_inverts_and_ignores_missing_axes():
    m = AxisMap(axis=1, scale=0.4, invert=True)
    assert m.value([0.0, 0.55], 0.1, 10 / 9) == pytest.approx(-0.2)
    assert AxisMap(axis=5).value([1.0, 1.0], 0.1, 10 / 9) == 0.0
    assert AxisMap(axis=-1).value([1.0], 0.1, 10 / 9) == 0.0


def test_released_dead_man_gives_the_neutral_reference():
    mapping = ReferenceMapping({"pitch": AxisMap(0, 0.4), "elevation_rate": AxisMap(1, 0.5)},
                               Shaping(enable_button=2))
    held = mapping.reference([1.0, 1.0], [0, 0, 1])
    assert held["pitch"] == pytest.approx(0.4) and held["elevation_rate"] == pytest.approx(0.5)
    assert mapping.reference([1.0, 1.0], [1, 1, 0]) == dict.fromkeys(held, 0.0)
    assert mapping.reference([1.0, 1.0], [1]) == dict.fromkeys(held, 0.0)  # too few buttons


def test_manual_mapping_flies_around_v_s_star_and_stops_the_motors_on_release():
    m = ManualMapping(v_s=AxisMap(1, 3.0), v_d=AxisMap(0, 1.0, invert=True), v_s_offset=6.6,
                      shaping=Shaping(enable_button=0))
    assert m.voltages([0.0, 0.0], [1]) == pytest.approx((6.6, 0.0))
    assert m.voltages([-0.55, 1.0], [1]) == pytest.approx((9.6, 0.5))
    assert m.voltages([-0.55, 1.0], [0]) == (0.0, 0.0)


# -- profiles ------------------------------------------------------------------------------

def test_the_part_iii_step_holds_0_5_from_7_to_9_s_exactly():
    p = parse_profile(["elevation_rate step 7.0 9.0 0.5"])
    assert p.sample(6.998)["elevation_rate"] == 0.0
    assert p.sample(7.0)["elevation_rate"] == 0.5
    assert p.sample(8.998)["elevation_rate"] == 0.5
    assert p.sample(9.0)["elevation_rate"] == 0.0
    assert p.sample(8.0)["pitch"] == 0.0
    assert p.breakpoints_ns() == (7 * NS, 9 * NS)


def test_segments_add_up_per_field():
    p = parse_profile(["pitch step 0 10 0.1", "pitch ramp 2 4 0 1", "pitch sine 5 inf 0.2 0.5",
                       "travel_rate hold 1 inf 0.3", "elevation square 0 2 0.1 1"])
    assert p.sample(1.0)["pitch"] == pytest.approx(0.1)
    assert p.sample(3.0)["pitch"] == pytest.approx(0.6)
    assert p.sample(4.0)["pitch"] == pytest.approx(0.1)  # the ramp's interval is [2, 4)
    assert p.sample(5.5)["pitch"] == pytest.approx(0.1 + 0.2 * math.sin(2 * math.pi * 0.25))
    assert p.sample(12.0)["pitch"] == pytest.approx(0.2 * math.sin(2 * math.pi * 3.5))
    assert p.sample(100.0)["travel_rate"] == 0.3
    assert p.sample(0.25)["elevation"] == 0.1 and p.sample(0.75)["elevation"] == -0.1
    assert p.end_ns is None


def test_a_sine_phase_is_in_degrees_from_the_segment_start():
    p = parse_profile(["pitch sine 1 2 0.5 1 90"])
    assert p.sample(1.0)["pitch"] == pytest.approx(0.5)
    assert p.sample(1.5)["pitch"] == pytest.approx(-0.5)


@pytest.mark.parametrize("segment, named", [
    ("elevation_rat step 7 9 0.5", "field 'elevation_rat'"),
    ("elevation_rate stp 7 9 0.5", "kind 'stp'"),
    ("elevation_rate step seven 9 0.5", "t_start='seven'"),
    ("elevation_rate step 7 6 0.5", "t_end='6'"),
    ("elevation_rate step 7 9", "step takes 1 argument"),
    ("elevation_rate step 7 9 0.5 1", "step takes 1 argument"),
    ("elevation_rate ramp 7 9 0.5 x", "V_END='x'"),
    ("elevation_rate ramp 7 inf 0 1", "a ramp needs a finite t_end"),
    ("pitch sine 0 9 0.1 -1", "FREQ_HZ='-1'"),
    ("pitch sine 0 9 0.1 1 a", "PHASE_DEG='a'"),
    ("pitch step 0 9 nan", "VALUE=nan must be finite"),
    ("elevation_rate 7 9 0.5", "kind '7' must be one of"),
    ("elevation_rate step 7", "needs '<field> <kind> <t_start> <t_end>"),
])
def test_a_malformed_segment_is_refused_with_its_index_text_and_field(segment, named):
    with pytest.raises(ProfileError) as err:
        parse_profile(["pitch step 0 1 0.1", segment])
    message = str(err.value)
    assert message.startswith(f"profile[1] {segment!r}: ")
    assert named in message


def test_an_empty_profile_is_refused():
    with pytest.raises(ProfileError, match="no segments"):
        parse_profile(["", "# nothing"])


def test_samples_lie_on_the_grid_and_on_every_step_edge():
    p = parse_profile(["pitch step 0.25 0.35 1"])
    times = sample_times_ns(p, 0, NS // 2, NS // 10)
    assert times == [NS // 10, NS // 5, NS // 4, 3 * NS // 10, 7 * NS // 20, 2 * NS // 5,
                     NS // 2]


# -- terminal keys -----------------------------------------------------------------------

def test_arrow_keys_come_as_escape_sequences_even_split_across_reads():
    d = KeyDecoder()
    assert d.feed(b"\x1b[Ca\x1b") == ["right", "a"]
    assert d.feed(b"[A") == ["up"]
    assert d.feed(b"\x1bOD") == ["left"]
    assert d.feed(b"\x1bx") == ["escape", "x"]


def test_keys_step_the_reference_within_its_limit_and_space_is_neutral():
    values = dict(pitch=0.0, elevation_rate=0.0, travel_rate=0.0, elevation=0.0)
    steps = dict(pitch=0.05, elevation_rate=0.1, travel_rate=0.1, elevation=0.05)
    limits = dict(pitch=0.12, elevation_rate=1.0, travel_rate=1.0, elevation=0.5)
    for key in ["right", "right", "right", "up", "a"]:
        assert apply_key(key, values, steps, limits)
    assert values == dict(pitch=0.12, elevation_rate=0.1, travel_rate=-0.1, elevation=0.0)
    assert not apply_key("z", values, steps, limits)
    apply_key(" ", values, steps, limits)
    assert set(values.values()) == {0.0}


# -- the device state from recorded events -----------------------------------------------

def recorded(lines):
    return [dev.event_from_json(line, f"line {i}") for i, line in enumerate(lines, 1)]


def test_recorded_events_build_the_ros_joy_state_and_unplugging_neutralizes_it():
    events = recorded([
        '{"t": 0.0, "event": "added", "name": "Pad", "axes": 2, "buttons": 3, "hats": 1}',
        '{"t": 0.1, "event": "axis", "axis": 0, "value": 0.5}',
        '{"t": 0.1, "event": "axis", "axis": 1, "value": -1.2}',
        '{"t": 0.2, "event": "button", "button": 2, "pressed": true}',
        '{"t": 0.3, "event": "hat", "hat": 0, "x": 1, "y": 1}',
        '{"t": 0.4, "event": "axis", "axis": 7, "value": 0.5}',
    ])
    state = dev.JoyState()
    state.apply_all([e for _, e in events])
    # SDL: right and back positive; ROS joy: left and forward positive.
    assert state.axes == [-0.5, 1.0, -1.0, 1.0]
    assert state.buttons == [0, 0, 1]
    assert state.connected and state.name == "Pad"
    state.apply(dev.Removed())
    assert not state.connected
    assert state.axes == [0.0] * 4 and state.buttons == [0] * 3
    state.apply(dev.AxisMoved(0, 1.0))  # nothing moves a pad that is gone
    assert state.axes[0] == 0.0


def test_replay_plays_events_on_its_clock_and_recording_round_trips(tmp_path):
    now = [100.0]
    events = [(0.0, dev.Added("Pad", 2, 1)), (0.5, dev.AxisMoved(1, 0.25)),
              (1.0, dev.Removed())]
    replay = dev.ReplayBackend(events, clock=lambda: now[0])
    assert replay.poll() == [dev.Added("Pad", 2, 1)]
    now[0] = 100.4
    assert replay.poll() == []
    now[0] = 101.0
    assert replay.poll() == [dev.AxisMoved(1, 0.25), dev.Removed()]
    path = tmp_path / "pad.jsonl"
    rec = dev.EventRecorder(path, clock=lambda: now[0])
    rec.write([e for _, e in events])
    rec.close()
    assert [e for _, e in dev.read_events(path)] == [e for _, e in events]


@pytest.mark.parametrize("line, named", [
    ('{"t": 0, "event": "axes", "axis": 0}', "event='axes'"),
    ('{"t": -1, "event": "removed"}', "t=-1"),
    ('{"t": 0, "event": "axis", "axis": 0}', "axis event"),
    ("not json", "not JSON"),
])
def test_a_bad_recorded_event_names_its_line(tmp_path, line, named):
    path = tmp_path / "bad.jsonl"
    path.write_text('{"t": 0, "event": "removed"}\n' + line + "\n")
    with pytest.raises(dev.DeviceError) as err:
        dev.read_events(path)
    assert f"{path}:2" in str(err.value) and named in str(err.value)


# -- the stick as the teleop reads it --------------------------------------------------------

def test_a_silent_stick_times_out_once_and_its_return_and_the_dead_man_are_told():
    from heli_joystick import stick
    from heli_joystick.mapping import Shaping
    from heli_joystick.stick import Stick

    s, shaping = Stick("manual"), Shaping(enable_button=1)
    assert not s.live and s.watch(10.0, 0.5) is None  # nothing heard: nothing to time out
    notes = s.joy([0.2, 0.5], [0, 1], 0.0, shaping, [0, 1])
    assert [(n.kind, n.text) for n in notes] == [(stick.DEAD_MAN, "dead-man button 1 held: flying")]
    assert s.live and s.joy([0.2, 0.5], [0, 1], 0.1, shaping, [0, 1]) == []
    assert s.watch(0.5, 0.5) is None
    note = s.watch(0.7, 0.5)
    assert note.kind == stick.TIMED_OUT and note.text == (
        "no /joy for 0.5 s: 0 V on both motors until it is back")
    assert not s.live and s.axes == [] and s.watch(0.9, 0.5) is None  # said once
    notes = s.joy([0.0], [0, 0], 1.0, shaping, [0, 1])
    assert [n.kind for n in notes] == [stick.BACK, stick.SHORT, stick.DEAD_MAN]
    assert notes[1].text.startswith("axis [1] is mapped but /joy has 1 axes: reads 0")
    assert notes[2].text == "dead-man button 1 released: 0 V on both motors"
    assert s.joy([0.0], [0, 0], 1.1, shaping, [0, 1]) == []  # a short /joy is told once
    s.mapping_changed()
    assert [n.kind for n in s.joy([0.0], [0, 0], 1.2, shaping, [0, 1])] == [stick.SHORT]
