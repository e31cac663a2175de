"""File access: H.264 video written and read back, masks, JSON, and the text inputs."""

from __future__ import annotations

import json
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
import pytest

from ssts_engine import io
from ssts_engine.errors import JointLogError, SstsError, SurgeryFormatError, VideoError

W, H = 64, 48


def pattern(i: int) -> np.ndarray:
    """Frame i: a white 8x8 square at x = 4 i on a grey ramp, so decoded order is checkable."""
    image = np.zeros((H, W, 3), np.uint8)
    image[..., 0] = np.linspace(40, 120, W, dtype=np.uint8)[None, :]
    image[..., 1] = 60
    image[..., 2] = np.linspace(30, 90, H, dtype=np.uint8)[:, None]
    x = (4 * i) % (W - 8)
    image[20:28, x : x + 8] = 255
    return image


def square_x(image: np.ndarray) -> int:
    """Column of the white square's left edge in a decoded frame."""
    bright = (image.min(axis=2) > 200)[20:28].all(axis=0)
    return int(np.flatnonzero(bright)[0])


def frames(n: int) -> Iterator[np.ndarray]:
    return (pattern(i) for i in range(n))


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("video") / "clip.mp4"
    io.write_video(path, frames(12), fps=25)
    return path


def test_probe_reports_size_count_and_timestamps_of_the_written_rate(video: Path) -> None:
    info = io.probe_video(video)
    assert (info.width, info.height, info.frame_count) == (W, H, 12)
    assert info.fps == pytest.approx(25.0)
    np.testing.assert_allclose(info.timestamps, np.arange(12) / 25.0, atol=1e-9)
    assert not info.timestamps.flags.writeable


@pytest.mark.parametrize(
    ("fps", "suffix"),
    [(29.97, ".mp4"), (Fraction(30000, 1001), ".mp4"), (7.5, ".mkv")],
    ids=["29.97", "30000/1001", "7.5 mkv"],
)
def test_non_integer_rates_keep_their_exact_timestamps(tmp_path: Path, fps: float, suffix: str) -> None:
    path = tmp_path / f"clip{suffix}"
    io.write_video(path, frames(10), fps=fps)
    info = io.probe_video(path)
    assert info.frame_count == 10
    # 29.97 fps is not 30 fps: by frame 9 an assumed rate would be 0.9 ms off. Matroska
    # stores milliseconds: its timestamps are the rate's, rounded to the millisecond.
    atol = 5e-4 if suffix == ".mkv" else 1e-6
    np.testing.assert_allclose(info.timestamps, np.arange(10) / float(fps), atol=atol)
    assert info.fps == pytest.approx(float(fps))


def _variable_rate(path: Path, times_s: list[float]) -> Path:
    """A video whose frames sit at the given times (ms), nominally 25 fps."""
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=25)
        stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
        stream.codec_context.time_base = Fraction(1, 1000)
        for i, t in enumerate(times_s):
            frame = av.VideoFrame.from_ndarray(pattern(i), format="rgb24")
            frame.pts, frame.time_base = round(t * 1000), Fraction(1, 1000)
            container.mux(stream.encode(frame))
        container.mux(stream.encode(None))
    return path


@pytest.mark.parametrize("suffix", [".mp4", ".mkv"])
def test_timestamps_come_from_the_container_not_from_a_rate(tmp_path: Path, suffix: str) -> None:
    # Irregular frame times starting 0.5 s into the stream: the timestamps are the pts,
    # counted from the stream's start.
    times = [0.5, 0.54, 0.6, 0.61, 0.75, 0.9, 1.3, 1.31]
    info = io.probe_video(_variable_rate(tmp_path / f"vfr{suffix}", times))
    assert info.frame_count == len(times)
    np.testing.assert_allclose(info.timestamps, np.array(times) - 0.5, atol=1e-9)


def test_read_frames_returns_the_requested_frames_in_presentation_order(video: Path) -> None:
    got = io.read_frames(video, [7, 0, 3, 7])
    assert sorted(got) == [0, 3, 7]
    for i, image in got.items():
        assert image.shape == (H, W, 3) and image.dtype == np.uint8
        assert square_x(image) == 4 * i
        # H.264 at crf 18 is close to the original, not equal to it.
        assert np.abs(image.astype(int) - pattern(i)).mean() < 3.0
    assert io.read_frames(video, []) == {}


def test_iter_frames_streams_a_range_and_matches_read_frames(video: Path) -> None:
    streamed = list(io.iter_frames(video, start=4, stop=9))
    assert [i for i, _ in streamed] == [4, 5, 6, 7, 8]
    assert [square_x(im) for _, im in streamed] == [16, 20, 24, 28, 32]
    picked = io.read_frames(video, [5])
    np.testing.assert_array_equal(streamed[1][1], picked[5])
    assert [i for i, _ in io.iter_frames(video)] == list(range(12))
    with pytest.raises(ValueError, match="start"):
        next(io.iter_frames(video, start=5, stop=2))


def test_stopping_iteration_early_is_fine(video: Path) -> None:
    it = io.iter_frames(video)
    assert next(it)[0] == 0
    it.close()
    assert io.probe_video(video).frame_count == 12  # the file is not held open


def test_frames_outside_the_video_are_named(video: Path) -> None:
    with pytest.raises(VideoError, match=r"frames 12-13 requested but the video has 12 frames"):
        io.read_frames(video, [2, 12, 13])
    with pytest.raises(VideoError, match="0-based"):
        io.read_frames(video, [-1])


def test_bad_frames_are_refused_and_leave_no_file(tmp_path: Path) -> None:
    target = tmp_path / "bad.mp4"
    with pytest.raises(VideoError, match="no frames"):
        io.write_video(target, [], fps=25)
    with pytest.raises(VideoError, match="even width and height"):
        io.write_video(target, [np.zeros((47, 64, 3), np.uint8)], fps=25)
    with pytest.raises(VideoError, match=r"\(H, W, 3\)"):
        io.write_video(target, [np.zeros((48, 64), np.uint8)], fps=25)
    with pytest.raises(VideoError, match="frame 1"):
        io.write_video(target, [pattern(0), np.zeros((32, 32, 3), np.uint8)], fps=25)
    for fps in (0, -25, float("nan"), float("inf")):
        with pytest.raises(VideoError, match="fps"):
            io.write_video(target, frames(2), fps=fps)
    with pytest.raises(VideoError, match="cannot write"):
        io.write_video(tmp_path / "clip.unknown-format", frames(2), fps=25)
    assert list(tmp_path.iterdir()) == []


def _truncated(source: Path, target: Path, keep: float) -> Path:
    data = source.read_bytes()
    target.write_bytes(data[: int(len(data) * keep)])
    return target


def _audio_only(path: Path) -> Path:
    with av.open(str(path), "w") as container:
        stream = container.add_stream("aac", rate=44100)
        frame = av.AudioFrame.from_ndarray(np.zeros((1, 1024), np.float32), format="fltp", layout="mono")
        frame.sample_rate = 44100
        container.mux(stream.encode(frame))
        container.mux(stream.encode(None))
    return path


def _raw_h264(path: Path) -> Path:
    with av.open(str(path), "w", format="h264") as container:
        stream = container.add_stream("libx264", rate=25)
        stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
        for image in frames(5):
            container.mux(stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")))
        container.mux(stream.encode(None))
    return path


def _mkv_without_frames(path: Path) -> Path:
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=25)
        stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
        container.start_encoding()
    return path


@pytest.mark.parametrize("check", ["decode", "keyframes"])
def test_bad_video_files_give_clear_errors(tmp_path: Path, video: Path, check: io.VideoCheck) -> None:
    mkv, mp4 = tmp_path / "long.mkv", tmp_path / "long.mp4"
    io.write_video(mkv, frames(50), fps=25)
    io.write_video(mp4, frames(50), fps=25)
    text = tmp_path / "notes.mp4"
    text.write_text("not a video\n" * 20)
    still = tmp_path / "still.png"
    cv2.imwrite(str(still), pattern(0))
    cases = {
        "no such file": tmp_path / "missing.mp4",
        "cannot open as a video": text,
        "a still image": still,
        "has no video stream": _audio_only(tmp_path / "sound.m4a"),
        "frames but the container declares 50": _truncated(mp4, tmp_path / "cut.mp4", 0.8),
        "truncated": _truncated(mkv, tmp_path / "cut.mkv", 0.8),
        "no presentation timestamp": _raw_h264(tmp_path / "raw.h264"),
    }
    for fragment, path in cases.items():
        with pytest.raises(VideoError, match=fragment) as info:
            io.probe_video(path, check)
        assert str(path) in str(info.value)
    for keep in (0.05, 0.1, 0.3, 0.7, 0.9):
        cut = _truncated(video, tmp_path / f"cut{keep}.mp4", keep)
        with pytest.raises(VideoError, match=f"cut{keep}"):
            io.probe_video(cut, check)
    with pytest.raises(VideoError):
        io.probe_video(_mkv_without_frames(tmp_path / "empty.mkv"), check)
    with pytest.raises(VideoError, match="no such file"):
        io.read_frames(tmp_path / "missing.mp4", [0])
    with pytest.raises(VideoError, match="no such file"):
        next(io.iter_frames(tmp_path / "missing.mp4"))


def _encoded(path: Path, codec: str, options: dict[str, str], pix_fmt: str = "yuv420p") -> Path:
    rng = np.random.default_rng(1)
    with av.open(str(path), "w") as container:
        stream = container.add_stream(codec, rate=25)
        stream.width, stream.height, stream.pix_fmt = 64, 48, pix_fmt
        stream.options = options
        for _ in range(40):
            image = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
            container.mux(stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")))
        container.mux(stream.encode())
    return path


@pytest.mark.parametrize(
    ("name", "codec", "options", "pix_fmt"),
    [
        ("bframes.mp4", "libx264", {"bf": "3", "g": "12"}, "yuv420p"),
        ("open-gop.mkv", "libx264", {"x264-params": "open-gop=1:keyint=10:bframes=2"}, "yuv420p"),
        ("no-pts.avi", "mpeg4", {}, "yuv420p"),  # AVI packets carry no pts: decoded instead
        ("vp9.webm", "libvpx-vp9", {}, "yuv420p"),
        ("lossless.mkv", "ffv1", {}, "bgr0"),
        ("mjpeg.avi", "mjpeg", {}, "yuvj420p"),
    ],
)
def test_checking_key_frames_finds_what_decoding_finds(
    tmp_path: Path, name: str, codec: str, options: dict[str, str], pix_fmt: str
) -> None:
    path = _encoded(tmp_path / name, codec, options, pix_fmt)
    decoded, packets = io.probe_video(path, "decode"), io.probe_video(path, "keyframes")
    assert packets.frame_count == decoded.frame_count == len(list(io.iter_frames(path))) == 40
    assert np.array_equal(packets.timestamps, decoded.timestamps)
    assert (packets.width, packets.height, packets.fps) == (decoded.width, decoded.height, decoded.fps)


@pytest.mark.parametrize(
    "mask",
    [
        np.eye(6, 8, dtype=bool),
        np.eye(6, 8, dtype=np.uint8),
        np.eye(6, 8, dtype=np.uint8) * 255,
        np.eye(6, 8, dtype=np.float64),
    ],
    ids=["bool", "0/1", "0/255", "float 0/1"],
)
def test_masks_round_trip_through_a_0_255_png(tmp_path: Path, mask: np.ndarray) -> None:
    path = tmp_path / "labels" / io.mask_filename(3)
    io.write_mask_png(path, mask)
    on_disk = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert on_disk.shape == (6, 8) and on_disk.dtype == np.uint8
    assert set(np.unique(on_disk).tolist()) == {0, 255}
    back = io.read_mask_png(path)
    assert back.dtype == np.uint8
    np.testing.assert_array_equal(back, np.eye(6, 8, dtype=np.uint8))
    assert sorted(p.name for p in path.parent.iterdir()) == ["00003.png"]  # no temp file left


def test_masks_of_other_tools_are_read_as_0_1(tmp_path: Path) -> None:
    truth = np.zeros((6, 8), np.uint8)
    truth[1:3, 2:6] = 1
    ones = tmp_path / "ones.png"
    cv2.imwrite(str(ones), truth)  # a 0/1 PNG
    np.testing.assert_array_equal(io.read_mask_png(ones), truth)
    rgba = np.zeros((6, 8, 4), np.uint8)
    rgba[..., :3] = 200  # colour everywhere: only the alpha channel says where the tool is
    rgba[..., 3] = truth * 255
    brush = tmp_path / "brush.png"
    cv2.imwrite(str(brush), rgba)
    np.testing.assert_array_equal(io.read_mask_png(brush), truth)


def test_bad_masks_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        io.write_mask_png(tmp_path / "m.png", np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="0/1 or 0/255"):
        io.write_mask_png(tmp_path / "m.png", np.array([[0, 1], [2, 255]], np.uint8))
    with pytest.raises(SstsError, match=r"missing\.png"):
        io.read_mask_png(tmp_path / "missing.png")
    (tmp_path / "text.png").write_text("not an image")
    with pytest.raises(SstsError, match="not a readable image"):
        io.read_mask_png(tmp_path / "text.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["text.png"]


def test_a_failed_atomic_write_leaves_no_temporary_file(tmp_path: Path) -> None:
    (tmp_path / "00001.png").mkdir()  # os.replace cannot put a file over a directory
    with pytest.raises(OSError):
        io.write_mask_png(tmp_path / "00001.png", np.zeros((4, 4), bool))
    assert [p.name for p in tmp_path.iterdir()] == ["00001.png"]


def test_mask_filenames_are_zero_padded_0_based_indices() -> None:
    assert io.mask_filename(0) == "00000.png"
    assert io.mask_filename(42) == "00042.png"
    assert io.mask_filename(123456) == "123456.png"
    with pytest.raises(ValueError):
        io.mask_filename(-1)


def test_write_json_is_indented_takes_numpy_and_refuses_nan(tmp_path: Path) -> None:
    path = tmp_path / "out" / "calibration.json"
    io.write_json(path, {"T_cam_robot": np.eye(2), "score": np.float32(0.5), "n": np.int64(3)})
    text = path.read_text()
    assert text.startswith('{\n  "T_cam_robot": [\n')
    assert json.loads(text) == {"T_cam_robot": [[1.0, 0.0], [0.0, 1.0]], "score": 0.5, "n": 3}
    with pytest.raises(ValueError):
        io.write_json(path, {"score": float("nan")})
    assert json.loads(path.read_text())["n"] == 3  # the failed write left the old file whole
    assert sorted(p.name for p in path.parent.iterdir()) == ["calibration.json"]


SURGERY = {
    "name": "t",
    "camera": {"width": 64, "height": 48, "fx": 50, "fy": 50, "cx": 32, "cy": 24},
    "robot": {
        "arms": [
            {
                "name": "left",
                "base_pose": np.eye(4).tolist(),
                "diameter_mm": 3.0,
                "bending_length_mm": 16.0,
                "tip_length_mm": 5.0,
                "joints": {"rotation": "rot", "insertion": "ins", "bending": "bend"},
            }
        ]
    },
    "hand_eye_guess": np.eye(4).tolist(),
}


def test_text_inputs_load_and_their_errors_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "surgery.json"
    path.write_bytes(json.dumps(SURGERY).encode("utf-8-sig"))  # Windows editors add a BOM
    surgery = io.load_surgery(path)
    assert surgery.joint_columns() == ["rot", "ins", "bend"]
    assert io.read_text(path).startswith("{")

    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps({**SURGERY, "camera": {"width": 64}}))
    with pytest.raises(SurgeryFormatError) as info:
        io.load_surgery(broken)
    assert info.value.field == "camera.height"
    assert "broken.json" in str(info.value)
    with pytest.raises(SurgeryFormatError, match=r"nowhere\.json"):
        io.load_surgery(tmp_path / "nowhere.json")
    with pytest.raises(SstsError, match=r"nowhere\.txt"):
        io.read_text(tmp_path / "nowhere.txt")

    log = tmp_path / "joints.csv"
    log.write_bytes(b"time_s,rot,ins,bend\r\n0,1,2,3\r\n1,2,3,4\r\n")
    assert io.load_joint_log(log, surgery).values.shape == (2, 3)
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,rot,ins\n0,1,2\n")
    with pytest.raises(JointLogError, match=r"bad\.csv: joint log column 'bend' missing"):
        io.load_joint_log(bad, surgery)
    with pytest.raises(JointLogError, match=r"nowhere\.csv"):
        io.load_joint_log(tmp_path / "nowhere.csv", surgery)


def test_a_labels_folder_reads_back_by_frame_index(tmp_path: Path) -> None:
    folder = tmp_path / "labels"
    for i in (3, 12):
        mask = np.zeros((6, 8), np.uint8)
        mask[i % 6, :] = 1
        io.write_mask_png(folder / io.mask_filename(i), mask)
    masks = io.read_mask_folder(folder)
    assert sorted(masks) == [3, 12]
    assert masks[3][3].all() and masks[3].sum() == 8 and masks[12][0].all()


def test_bad_labels_folders_are_named(tmp_path: Path) -> None:
    with pytest.raises(SstsError, match="no such folder"):
        io.read_mask_folder(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(SstsError, match=r"no NNNNN\.png"):
        io.read_mask_folder(tmp_path / "empty")
    io.write_mask_png(tmp_path / "odd" / "frame_a.png", np.zeros((4, 4), np.uint8))
    with pytest.raises(SstsError, match=r"frame_a\.png"):
        io.read_mask_folder(tmp_path / "odd")


def test_pictures_are_written_as_rgb(tmp_path: Path) -> None:
    picture = np.zeros((4, 5, 3), np.uint8)
    picture[..., 0] = 200  # red
    io.write_image(tmp_path / "p.png", picture)
    back = cv2.imread(str(tmp_path / "p.png"))
    assert back.shape == (4, 5, 3) and (back[..., 2] == 200).all() and (back[..., 0] == 0).all()
    with pytest.raises(ValueError, match=r"\.gif"):
        io.write_image(tmp_path / "p.gif", picture)
    io.write_text(tmp_path / "r.html", "<p>é</p>")
    assert (tmp_path / "r.html").read_text(encoding="utf-8") == "<p>é</p>"
