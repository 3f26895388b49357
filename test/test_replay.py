"""Bag replay without ROS: synthetic rosbag2 MCAP bags written with the mcap library."""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.writer import CompressionType, Writer

from gear_dynamics_ros.cli import main
from gear_dynamics_ros.monitor.config import default_values, validate_config
from gear_dynamics_ros.monitor.speed_checks import value_reject_reasons
from gear_dynamics_ros.recording.bag_reader import BagError, list_topics, read_field
from gear_dynamics_ros.recording.rosbags_types import typestore
from gear_dynamics_ros.replay import decimate, replay

RAMP_RPM = np.linspace(130.0, 12700.0, 4000)  # sun speed, fixed carrier: f_m 100 Hz .. 10 kHz


def _float64_cdr(value: float) -> bytes:
    return b"\x00\x01\x00\x00" + struct.pack("<d", value)


def write_bag(path: Path, speeds_rpm, *, joint_state=False, extra_topic=True, compression=CompressionType.ZSTD, chunk_size=4096):
    """A bag like `ros2 bag record -s mcap` writes: one speed topic, optionally a second topic."""
    store = typestore()
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        w = Writer(f, compression=compression, chunk_size=chunk_size)
        w.start(profile="ros2", library="test")
        if joint_state:
            text, _ = store.generate_msgdef("sensor_msgs/msg/JointState", ros_version=2)
            sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", text.encode())
            cid = w.register_channel("/joint_states", "cdr", sid)
            js = store.types["sensor_msgs/msg/JointState"]
            hdr = store.types["std_msgs/msg/Header"]
            tm = store.types["builtin_interfaces/msg/Time"]
        else:
            sid = w.register_schema("std_msgs/msg/Float64", "ros2msg", b"float64 data\n")
            cid = w.register_channel("/sun_speed", "cdr", sid)
        other = None
        if extra_topic:
            osid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
            other = w.register_channel("/chatter", "cdr", osid)
        for i, rpm in enumerate(speeds_rpm):
            t = 1_000_000_000 + i * 5_000_000  # 200 Hz
            if joint_state:
                msg = js(
                    header=hdr(stamp=tm(sec=t // 10**9, nanosec=t % 10**9), frame_id=""),
                    name=["ring_joint", "sun_joint"],
                    position=np.zeros(2),
                    velocity=np.array([0.0, rpm * 2 * np.pi / 60]),
                    effort=np.zeros(0),
                )
                data = bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
            else:
                data = _float64_cdr(rpm)
            w.add_message(cid, log_time=t, publish_time=t, data=data, sequence=i)
            if other is not None and i % 50 == 0:
                w.add_message(other, log_time=t, publish_time=t, data=b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00", sequence=i)
        w.finish()
    return path


def _node_config(**changes):
    return validate_config(default_values("") | changes)


@pytest.fixture(scope="module")
def ramp_bag(tmp_path_factory):
    speeds = RAMP_RPM.copy()
    speeds[[10, 20, 30]] = [np.nan, -50.0, 0.0]  # rejected: nan and zero; negative is fine (reversible)
    return write_bag(tmp_path_factory.mktemp("bag") / "ramp.mcap", speeds), speeds


def test_reader_gets_every_value_and_counts_topics(ramp_bag):
    path, speeds = ramp_bag
    s = read_field(path, "/sun_speed")
    assert s.damage is None
    np.testing.assert_array_equal(s.values, speeds)
    assert s.log_time_ns[1] - s.log_time_ns[0] == 5_000_000
    topics = list_topics(path)
    assert topics["/sun_speed"].count == speeds.size
    assert topics["/chatter"].count == len(range(0, speeds.size, 50))


def test_replay_equals_the_monitor_sample_by_sample(ramp_bag, example):
    path, speeds = ramp_bag
    result = replay(path, "/sun_speed", member="sun", units="rpm")
    assert result.model_source.startswith("built-in example")
    reasons = dict(zip(*np.unique(result.reasons, return_counts=True), strict=True))
    assert reasons == {"": speeds.size - 2, "nan": 1, "zero": 1}
    # the same judgement as the node's, and the same model numbers
    cfg = _node_config()
    rad_s = speeds * 2 * np.pi / 60
    np.testing.assert_array_equal(result.reasons, value_reject_reasons(cfg, example, "sun", rad_s))
    ok = result.accepted
    f_m = 47 * np.abs(rad_s[ok]) / (2 * np.pi)
    np.testing.assert_allclose(result.evaluation.mesh_frequency_hz, f_m, rtol=1e-14)
    direct = result.analysis.monitor.evaluate(f_m)
    np.testing.assert_array_equal(result.evaluation.resonance_index, direct.resonance_index)
    np.testing.assert_array_equal(result.evaluation.level, direct.level)
    np.testing.assert_allclose(result.evaluation.force_n, direct.force_n, rtol=1e-12)
    # the ramp passes through resonances: some time within the bands
    assert result.analysis.occupancy.table()


def test_band_occupancy_sample_by_sample_equals_the_whole_recording(ramp_bag):
    """The node adds one sample at a time (a plain-float path), the replay a whole array:
    the seconds and cycles within each band are the same numbers, bit for bit."""
    from gear_dynamics_ros.monitor.resonance import BandOccupancy

    path, _ = ramp_bag
    result = replay(path, "/sun_speed", member="sun", units="rpm")
    ev, monitor = result.evaluation, result.analysis.monitor
    t = np.cumsum(np.full(ev.mesh_frequency_hz.size, 0.005))
    t[40:] += 2.0  # a gap longer than max_gap_s
    whole, one_by_one = BandOccupancy(monitor), BandOccupancy(monitor)
    whole.add(t, ev)
    for i in range(t.size):
        one_by_one.add(t[i : i + 1], monitor.evaluate(ev.mesh_frequency_hz[i : i + 1]))
    assert whole.seconds[:, 1].sum() > 0
    np.testing.assert_array_equal(one_by_one.seconds, whole.seconds)
    np.testing.assert_array_equal(one_by_one.cycles, whole.cycles)


def test_joint_state_field_by_name_and_index_give_the_same_result(tmp_path):
    bag = write_bag(tmp_path / "js" / "js_0.mcap", RAMP_RPM[:500], joint_state=True, extra_topic=False)
    (tmp_path / "js" / "metadata.yaml").write_text(
        yaml.safe_dump(
            {"rosbag2_bagfile_information": {"version": 9, "storage_identifier": "mcap", "relative_file_paths": ["js_0.mcap"]}}
        )
    )
    by_name = replay(tmp_path / "js", "/joint_states", "velocity[name=sun_joint]", member="sun")
    by_index = replay(bag, "/joint_states", "velocity[1]", member="sun", units="rad/s")
    assert by_name.units == "rad/s"  # JointState default (REP 103)
    np.testing.assert_allclose(by_name.rad_s, RAMP_RPM[:500] * 2 * np.pi / 60, rtol=1e-15)
    np.testing.assert_array_equal(by_name.evaluation.margin_percent, by_index.evaluation.margin_percent)
    # header stamps are the time axis for stamped types
    assert by_name.time_s[1] - by_name.time_s[0] == pytest.approx(0.005)


def test_missing_topic_lists_the_topics(ramp_bag):
    path, _ = ramp_bag
    with pytest.raises(BagError, match=r"'/sun' is not in the bag; topics: /sun_speed \(std_msgs/msg/Float64\), /chatter"):
        read_field(path, "/sun")


def test_non_numeric_field_names_the_type_and_its_fields(tmp_path):
    bag = write_bag(tmp_path / "js.mcap", RAMP_RPM[:20], joint_state=True, extra_topic=False)
    with pytest.raises(
        BagError,
        match=r"topic '/joint_states', field 'header': 'header' of sensor_msgs/msg/JointState is std_msgs/msg/Header, "
        r"not a number \(its fields: stamp, frame_id\)",
    ):
        replay(bag, "/joint_states", "header", member="sun")
    with pytest.raises(BagError, match=r"has no field 'speed' \(fields: header, name, position, velocity, effort\)"):
        replay(bag, "/joint_states", "speed", member="sun")


def test_truncated_bag_is_analysed_up_to_the_break(tmp_path, ramp_bag):
    path, speeds = ramp_bag
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    s = read_field(cut, "/sun_speed")
    assert s.damage and "reading stopped at byte" in s.damage
    assert 0 < s.values.size < speeds.size
    np.testing.assert_array_equal(s.values, speeds[: s.values.size])  # what came before is intact


def _chunk_spans(path):
    """(start, end) byte offsets of every chunk record in an MCAP file."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    spans = []
    with open(path, "rb") as f:
        start = 8
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                spans.append((start, f.tell()))
            start = f.tell()
    return spans


def test_bit_flip_is_reported_where_it_is(tmp_path, ramp_bag):
    path, speeds = ramp_bag
    data = bytearray(path.read_bytes())
    start, end = _chunk_spans(path)[len(_chunk_spans(path)) // 2]
    data[(start + end) // 2] ^= 0x10  # inside the compressed data of a chunk half-way
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(bytes(data))
    s = read_field(bad, "/sun_speed")
    assert s.damage and "reading stopped at byte" in s.damage
    assert 0 < s.values.size < speeds.size
    np.testing.assert_array_equal(s.values, speeds[: s.values.size])


def test_decimation_keeps_the_sample_nearest_a_resonance():
    t = np.arange(10) * 0.004  # 4 ms apart; 10 ms periods: [0,4,8] [12,16] [20,24,28] [32,36]
    margin = np.array([5, -1, 3, 2, -8, 9, 0.5, -4, 7, 6.0])
    keep = decimate(t, margin, 0.01)
    np.testing.assert_array_equal(keep, [1, 3, 6, 9])
    np.testing.assert_array_equal(decimate(t, margin, 0.0), np.arange(10))


def test_cli_writes_every_output(ramp_bag, tmp_path, capsys):
    path, speeds = ramp_bag
    out = tmp_path / "out"
    code = main(
        [
            "replay",
            str(path),
            "--speed-topic",
            "/sun_speed",
            "--member",
            "sun",
            "--units",
            "rpm",
            "--output",
            str(out),
            "--timeline-period",
            "0",
            "--progress",
            "off",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "accepted 3998, rejected 2" in text
    header = (out / "timeline.csv").read_text().split("\n", 1)[0].split(",")
    assert header[:3] == ["stamp_ns", "time_s", "speed_rad_s"]
    timeline = np.loadtxt(out / "timeline.csv", delimiter=",", skiprows=1)
    assert timeline.shape == (speeds.size - 2, 12)
    column = {name: timeline[:, k] for k, name in enumerate(header)}
    js = json.loads((out / "timeline.json").read_text())
    np.testing.assert_allclose(js["mesh_frequency_hz"], column["mesh_frequency_hz"], rtol=1e-8)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["rejected"] == {"nan": 1, "zero": 1}
    bands = json.loads((out / "bands.json").read_text())
    assert bands["modes"] and all(m["seconds_within_warning_band"] >= m["seconds_within_error_band"] for m in bands["modes"])
    assert (out / "campbell.png").stat().st_size > 10_000
    # the results MCAP, read back independently
    from rosbags.highlevel import AnyReader

    with AnyReader([out / "replay.mcap"]) as reader:
        conns = [c for c in reader.connections if c.topic == "/resonance_status"]
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    assert len(msgs) == timeline.shape[0]
    np.testing.assert_allclose([m.margin_percent for m in msgs], column["margin_percent"], rtol=1e-8)
    assert {m.harmonic for m in msgs} <= {1, 2}


def test_cli_bad_bag_exits_2_with_the_topics(ramp_bag, capsys):
    path, _ = ramp_bag
    assert main(["replay", str(path), "--speed-topic", "/nope", "--progress", "off"]) == 2
    err = capsys.readouterr().err
    assert "topics: /sun_speed (std_msgs/msg/Float64)" in err
    assert main(["replay", "/no/such/bag", "--progress", "off"]) == 2
    assert "no such bag" in capsys.readouterr().err


# --------------------------------------------------------------------------- bags as rigs record them


def _bands(out: Path) -> list[dict]:
    return json.loads((out / "bands.json").read_text())["modes"]


def _replay_cli(bag: Path, out: Path, *extra: str) -> int:
    return main(["replay", str(bag), "--speed-topic", "/sun_speed", "--member", "sun", "--units", "rpm", "--output", str(out),
                 "--progress", "off", "--no-rrd", *extra])  # fmt: skip


@pytest.fixture(scope="module")
def sweep():
    """A sun speed sweep through several resonances, 200 Hz, epoch stamps from T0."""
    return np.concatenate([RAMP_RPM, RAMP_RPM[::-1]])


def test_a_split_bag_without_metadata_replays_as_the_single_file(tmp_path, sweep, capsys):
    from bag_fixtures import T0, speed_mcap, speed_messages

    whole = speed_mcap(tmp_path / "whole.mcap", speed_messages(sweep))
    split = tmp_path / "split"
    per = sweep.size // 12 + 1
    for k in range(12):  # _0 .. _11, no metadata.yaml: name order would put _10, _11 before _2
        a = k * per
        speed_mcap(split / f"split_{k}.mcap", speed_messages(sweep[a : a + per], T0 + a * 5_000_000))
    assert _replay_cli(whole, tmp_path / "a") == 0
    assert _replay_cli(split, tmp_path / "b") == 0
    assert "12 files read in order of their first message" in capsys.readouterr().out
    assert _bands(tmp_path / "b") == _bands(tmp_path / "a") and _bands(tmp_path / "a")
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summary["time_order"]["samples_out_of_order"] == 0 and summary["time_order"]["analysed"].startswith("as recorded")


def test_overlapping_files_and_a_late_block_are_put_in_time_order_and_reported(tmp_path, sweep, capsys):
    from bag_fixtures import metadata_yaml, speed_mcap, speed_messages

    messages = speed_messages(sweep)
    in_order = speed_mcap(tmp_path / "in_order.mcap", messages)
    late = messages[:3000] + messages[3100:3600] + messages[3000:3100] + messages[3600:]  # a block of 100 written late
    speed_mcap(tmp_path / "late.mcap", late)
    bag = tmp_path / "overlap"  # two files, each in order, whose spans overlap over samples 2000-3000 (5 s)
    speed_mcap(bag / "overlap_0.mcap", messages[:2000] + messages[2000:3000:2])
    speed_mcap(bag / "overlap_1.mcap", messages[2001:3000:2] + messages[3000:])
    metadata_yaml(bag, "mcap", ["overlap_0.mcap", "overlap_1.mcap"], version=9, ros_distro="jazzy")
    assert _replay_cli(in_order, tmp_path / "a") == 0
    reference = _bands(tmp_path / "a")
    capsys.readouterr()
    for name, path in (("late", tmp_path / "late.mcap"), ("overlap", bag)):
        assert _replay_cli(path, tmp_path / name) == 0
        text = capsys.readouterr().out
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        order = summary["time_order"]
        assert order["analysed"] == "sorted by sample time (stable)" and order["samples_out_of_order"] > 0
        assert f"{order['samples_out_of_order']} of {sweep.size} samples were out of time order" in text
        assert _bands(tmp_path / name) == reference, name
        stamps = np.loadtxt(tmp_path / name / "timeline.csv", delimiter=",", skiprows=1, usecols=0, dtype=np.int64)
        assert np.all(np.diff(stamps) > 0)
    assert json.loads((tmp_path / "late" / "summary.json").read_text())["time_order"]["samples_out_of_order"] == 100
    assert (
        json.loads((tmp_path / "overlap" / "summary.json").read_text())["time_order"]["samples_out_of_order"] == 499
    )  # 2001 ... 2997 come after 2998


def test_timeline_times_are_written_at_full_precision(tmp_path, sweep):
    from bag_fixtures import speed_mcap, speed_messages

    bag = speed_mcap(tmp_path / "epoch.mcap", speed_messages(sweep[:6000], step_ns=1_000_000))  # 1 kHz, epoch stamps
    assert _replay_cli(bag, tmp_path / "out", "--timeline-period", "0") == 0
    table = np.loadtxt(tmp_path / "out" / "timeline.csv", delimiter=",", skiprows=1, usecols=(0, 1), dtype=object)
    stamp_ns = table[:, 0].astype(np.int64)
    time_s = table[:, 1].astype(float)
    assert np.unique(time_s).size == time_s.size == np.unique(stamp_ns).size  # 6000 distinct times
    js = json.loads((tmp_path / "out" / "timeline.json").read_text())
    assert js["stamp_ns"] == stamp_ns.tolist()
    np.testing.assert_array_equal(time_s, js["time_s"])  # the CSV's seconds are the same float64 values
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["first_stamp_ns"] == int(stamp_ns[0]) and summary["first_stamp"].endswith(f".{stamp_ns[0] % 10**9:09d}Z")


@pytest.mark.parametrize(
    ("field", "message"),
    [
        ("float64_values[7]", r"'float64_values' of test_msgs/msg/Arrays is float64\[3\]; the index must be 0 to 2"),
        ("float64_values[name=sun]", r"selecting by name needs a 'name' array of strings"),
        ("basic_types_values[1]", r"is test_msgs/msg/BasicTypes, not a number \(its fields: bool_value"),
    ],
)
def test_bad_input_exits_2_naming_the_topic_and_field(tmp_path, capsys, field, message):
    from bag_fixtures import ARRAYS, BASIC_TYPES, DELIMITER, T0, arrays, mcap_file, msgs_store_of_test_msgs

    store = msgs_store_of_test_msgs()
    text = ARRAYS + f"\n{DELIMITER}\nMSG: test_msgs/BasicTypes\n" + BASIC_TYPES
    msgs = [(T0 + i, bytes(store.serialize_cdr(arrays(store, i), "test_msgs/msg/Arrays"))) for i in range(5)]
    bag = mcap_file(tmp_path / "arrays.mcap", {"/array_topic": ("test_msgs/msg/Arrays", text, msgs)})
    code = main(["replay", str(bag), "--speed-topic", "/array_topic", "--field", field, "--progress", "off", "--no-rrd"])
    assert code == 2
    err = capsys.readouterr().err
    assert re.search(f"topic '/array_topic', field '{re.escape(field)}': .*{message}", err), err


def test_service_event_and_short_schema_name_bags_replay(tmp_path):
    from bag_fixtures import BASIC_TYPES, T0, basic_types, mcap_file, msgs_store_of_test_msgs, service_event

    store = msgs_store_of_test_msgs()
    srv = BASIC_TYPES + "---\nint64 int64_value\nstring string_value\n"
    event = "test_msgs/msg/BasicTypes_Event"
    events = [(T0 + i * 10**7, bytes(store.serialize_cdr(service_event(store, i, request=True), event))) for i in range(50)]
    bag = mcap_file(tmp_path / "events.mcap", {"/test_service1/_service_event": ("test_msgs/srv/BasicTypes_Event", srv, events)})
    result = replay(bag, "/test_service1/_service_event", "request[0].float64_value", member="sun", units="rpm")
    np.testing.assert_array_equal(result.series.values, 100.0 + np.arange(50))
    assert result.accepted.all() and result.units == "rpm"
    short = [
        (T0 + i * 10**7, bytes(store.serialize_cdr(basic_types(store, 1000 + i), "test_msgs/msg/BasicTypes"))) for i in range(50)
    ]
    bag = mcap_file(tmp_path / "seek.mcap", {"topic1": ("test_msgs/BasicTypes", BASIC_TYPES, short)})
    result = replay(bag, "topic1", "float64_value", member="sun", units="rpm")
    assert result.accepted.all() and result.series.values[0] == 1100.0


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 300), st.integers(-4, 4)), min_size=1, max_size=80),
    st.sampled_from([0.01, 0.05, 0.3]),
)
def test_decimation_of_times_in_order_equals_the_sorting_one(samples, period):
    """The O(n) path (times in order, the replay's case) keeps what a sort by (period, |margin|) keeps."""
    t = np.sort(np.array([s[0] for s in samples], float)) * 1e-3
    margin = np.array([s[1] for s in samples], float)
    bins = np.floor((t - t[0]) / period).astype(np.int64)
    order = np.lexsort((np.abs(margin), bins))
    first = np.ones(order.size, dtype=bool)
    first[1:] = bins[order][1:] != bins[order][:-1]
    np.testing.assert_array_equal(decimate(t, margin, period), np.sort(order[first]))
    shuffled = np.random.default_rng(len(samples)).permutation(t.size)  # out of order: the sorting path
    assert set(t[shuffled][decimate(t[shuffled], margin[shuffled], period)]) <= set(t)


# --------------------------------------------------------------------------- the Campbell PNG


def _image(path: Path) -> np.ndarray:
    from matplotlib import image

    return image.imread(path)


def test_campbell_png_from_the_drawing_process_is_the_pyplot_drawing(tmp_path, ramp_bag):
    """The PNG drawn in the child process (viz.png_process, on a Figure with the Agg canvas)
    has the pixels of the same diagram drawn through pyplot in this process."""
    import math

    from gear_dynamics_ros.replay import write_outputs
    from gear_dynamics_ros.viz.plotting import save_figure
    from gear_dynamics_ros.viz.png_process import PngProcess

    path, _ = ramp_bag
    result = replay(path, "/sun_speed", progress=None)
    png = PngProcess()
    paths = write_outputs(result, tmp_path / "out", period=0.01, rrd=False, png=png)
    assert png.proc.returncode == 0 and png.problem is None  # drawn there, not here
    # the same diagram as the replay drew it before (pyplot, this process)
    model = result.analysis.model
    member = model.input_member()
    path_rpm = np.abs(result.speeds()[member]) * 60 / (2 * math.pi)
    top_rpm = float(path_rpm.max()) * 1.1
    campbell = model.run_campbell(speed_rpm=np.linspace(0.0, top_rpm, 200), member=member, stagger=result.config.stagger_rad)
    campbell.resonances = list(result.analysis.monitor.resonances)
    ax = campbell.plot(path_rpm=path_rpm, path_hz=result.evaluation.mesh_frequency_hz)
    per_rpm = float(model.mesh_frequency_hz(member, 2 * math.pi / 60))
    ax.set_ylim(0, per_rpm * top_rpm * result.analysis.gearset.excitation.harmonics)
    save_figure(ax, tmp_path / "pyplot.png")
    drawn, expected = _image(Path(paths["campbell"])), _image(tmp_path / "pyplot.png")
    assert drawn.shape == expected.shape == (720, 1080, 4)
    np.testing.assert_array_equal(drawn, expected)


def test_campbell_png_is_drawn_here_when_the_drawing_process_fails(tmp_path, ramp_bag, caplog):
    from gear_dynamics_ros.replay import write_outputs
    from gear_dynamics_ros.viz.png_process import PngProcess

    path, _ = ramp_bag
    result = replay(path, "/sun_speed", progress=None)
    broken = PngProcess(python=str(tmp_path / "no-such-python"))
    assert broken.proc is None and "cannot start" in broken.problem
    paths = write_outputs(result, tmp_path / "a", period=0.01, rrd=False, png=broken)
    assert any("campbell.png: cannot start the drawing process" in r.getMessage() for r in caplog.records)
    write_outputs(result, tmp_path / "b", period=0.01, rrd=False)  # no drawing process: drawn here
    np.testing.assert_array_equal(_image(Path(paths["campbell"])), _image(tmp_path / "b" / "campbell.png"))
