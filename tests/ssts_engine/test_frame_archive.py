"""Zip and tar archives of numbered frames made lossless videos: order, pixels, and every refusal.

The reference for pixels is OpenCV's own decoding of each image file (`cv2.imread`), and
for order the numbers in the names; the video is read back with `ssts_engine.io`.
"""

from __future__ import annotations

import gzip
import hashlib
import io as pyio
import tarfile
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np
import pytest

from ssts_engine import io
from ssts_engine.errors import FrameArchiveError, FrameArchiveTooLarge, FrameSizeMismatch, VideoError
from ssts_engine.frame_archive import FrameArchive, FrameArchiveInfo, FrameArchiveLimits, sniff_archive

W, H = 37, 23  # odd on purpose: FFV1 needs no even size


def frame(i: int, w: int = W, h: int = H) -> np.ndarray:
    """RGB frame i: noise of seed i, so every pixel value and every frame differs."""
    return np.random.default_rng(i).integers(0, 256, (h, w, 3), dtype=np.uint8)


def png(rgb: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]) if rgb.ndim == 3 else rgb)
    assert ok
    return data.tobytes()


def jpeg(rgb: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return data.tobytes()


def decoded(data: bytes, tmp_path: Path, name: str = "ref") -> np.ndarray:
    """The image as OpenCV reads it from a file, RGB: the independent reference."""
    path = tmp_path / name
    path.write_bytes(data)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    assert bgr is not None
    return bgr[..., ::-1]


def make_zip(members: Sequence[tuple[str, bytes]], compression: int = zipfile.ZIP_DEFLATED) -> bytes:
    buf = pyio.BytesIO()
    with zipfile.ZipFile(buf, "w", compression) as z:
        for name, data in members:
            z.writestr(name, data)
    return buf.getvalue()


def make_tar(members: Sequence[tuple[str, bytes]], mode: str = "w", fmt: int = tarfile.PAX_FORMAT) -> bytes:
    buf = pyio.BytesIO()
    with tarfile.open(fileobj=buf, mode=mode, format=fmt) as t:  # type: ignore[call-overload]
        for name, data in members:
            info = tarfile.TarInfo(name)
            info.size = len(data)
            t.addfile(info, pyio.BytesIO(data))
    return buf.getvalue()


def convert(tmp_path: Path, data: bytes, fps: float = 25, **kwargs: object) -> tuple[FrameArchiveInfo, Path]:
    archive = tmp_path / "upload.part"
    archive.write_bytes(data)
    video = tmp_path / "out" / "video.mkv"
    info = io.convert_frame_archive(archive, video, fps, **kwargs)  # type: ignore[arg-type]
    return info, video


def read_all(video: Path) -> list[np.ndarray]:
    return [image for _, image in io.iter_frames(video)]


class TestSniff:
    @pytest.mark.parametrize(
        ("data", "expected"),
        [
            (make_zip([("0.png", b"x")]), "zip"),
            (make_zip([]), "zip"),
            (make_tar([("0.png", b"x")]), "tar"),
            (make_tar([("0.png", b"x")], fmt=tarfile.GNU_FORMAT), "tar"),
            (make_tar([("0.png", b"x")], mode="w:gz"), "tar.gz"),
            (gzip.compress(b"not a tar" * 100), None),
            (png(frame(0)), None),
            (b"\x00\x00\x00\x20ftypisom" + b"\x00" * 600, None),
            (b"", None),
            (make_tar([]), "tar"),
            (make_tar([], mode="w:gz"), "tar.gz"),
            (b"\x00" * (1024 * 1024), None),  # a broken video, not an empty tar
        ],
        ids=[
            "zip",
            "empty-zip",
            "tar-pax",
            "tar-gnu",
            "tar.gz",
            "gzip-not-tar",
            "png",
            "mp4",
            "empty",
            "empty-tar",
            "empty-tar.gz",
            "zeros",
        ],
    )
    def test_by_content(self, data: bytes, expected: str | None, tmp_path: Path) -> None:
        assert sniff_archive(data[:4096], len(data)) == expected
        path = tmp_path / "no-telling-name.bin"  # never by the name
        path.write_bytes(data)
        assert io.frame_archive_format(path) == expected


class TestConvert:
    def test_zip_of_pngs_round_trips_bit_exactly_in_numeric_order(self, tmp_path: Path) -> None:
        numbers = [10, 2, 1, 33]  # archive order is not frame order; 10 sorts after 2
        members = [(f"clip/frame_{n}.png", png(frame(n))) for n in numbers]
        info, video = convert(tmp_path, make_zip(members))
        order = sorted(numbers)
        back = read_all(video)
        assert len(back) == 4
        for image, n in zip(back, order, strict=True):
            np.testing.assert_array_equal(image, frame(n))
        assert (info.format, info.frame_count, info.width, info.height) == ("zip", 4, W, H)
        assert (info.first_name, info.last_name) == ("clip/frame_1.png", "clip/frame_33.png")
        assert (info.first_number, info.last_number, info.missing_numbers) == (1, 33, 29)

    def test_timestamps_are_i_over_fps(self, tmp_path: Path) -> None:
        members = [(f"{n:03d}.png", png(frame(n))) for n in range(5)]
        _, video = convert(tmp_path, make_zip(members), fps=25)
        np.testing.assert_allclose(io.probe_video(video).timestamps, np.arange(5) / 25, atol=1e-9)
        _, video = convert(tmp_path, make_zip(members), fps=30)
        # Matroska keeps milliseconds.
        np.testing.assert_allclose(io.probe_video(video).timestamps, np.arange(5) / 30, atol=5e-4)

    def test_tar_of_jpegs_stores_them_as_decoded(self, tmp_path: Path) -> None:
        members = [(f"{n}.jpg", jpeg(frame(n))) for n in (3, 1, 2)]
        info, video = convert(tmp_path, make_tar(members))
        assert info.format == "tar"
        by_number = dict(members)
        for image, n in zip(read_all(video), (1, 2, 3), strict=True):
            np.testing.assert_array_equal(image, decoded(by_number[f"{n}.jpg"], tmp_path, f"{n}.jpg"))

    def test_gzipped_tar_leaves_no_scratch_file(self, tmp_path: Path) -> None:
        members = [(f"f{n}.png", png(frame(n))) for n in range(3)]
        info, video = convert(tmp_path, make_tar(members, mode="w:gz"))
        assert info.format == "tar.gz"
        np.testing.assert_array_equal(read_all(video)[2], frame(2))
        assert sorted(p.name for p in video.parent.iterdir()) == ["video.mkv"]

    def test_folders_and_junk_are_skipped(self, tmp_path: Path) -> None:
        members = [
            ("frames/", b""),
            ("frames/0.png", png(frame(0))),
            ("frames/1.png", png(frame(1))),
            ("__MACOSX/frames/._0.png", b"\x00\x05\x16\x07apple double"),
            ("frames/.DS_Store", b"\x00\x00\x00\x01Bud1"),
            ("frames/Thumbs.db", b"\xd0\xcf\x11\xe0"),
        ]
        info, video = convert(tmp_path, make_zip(members))
        assert (info.frame_count, info.skipped) == (2, 4)
        assert len(read_all(video)) == 2

    def test_member_names_never_become_paths(self, tmp_path: Path) -> None:
        """A zip-slip archive is read like any other: its names only give numbers."""
        work = tmp_path / "a" / "b"
        work.mkdir(parents=True)
        members = [("../../escaped_0.png", png(frame(0))), ("/tmp/../../escaped_1.png", png(frame(1)))]
        info, video = convert(work, make_zip(members))
        assert info.first_name == "../../escaped_0.png"
        np.testing.assert_array_equal(read_all(video)[1], frame(1))
        assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file()) == [
            "a/b/out/video.mkv",
            "a/b/upload.part",
        ]

    def test_grey_and_alpha_pngs_become_rgb(self, tmp_path: Path) -> None:
        grey = frame(0)[..., 0]
        rgba = np.dstack([frame(1), np.full((H, W), 7, np.uint8)])
        rgba_png = cv2.imencode(".png", cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA))[1].tobytes()
        _, video = convert(tmp_path, make_zip([("0.png", png(grey)), ("1.png", rgba_png)]))
        back = read_all(video)
        np.testing.assert_array_equal(back[0], np.repeat(grey[..., None], 3, axis=2))
        np.testing.assert_array_equal(back[1], frame(1))

    def test_deterministic(self, tmp_path: Path) -> None:
        """Equal archives give equal bytes, so storage keeps one copy."""
        data = make_zip([(f"{n}.png", png(frame(n))) for n in range(3)])
        (tmp_path / "1").mkdir()
        (tmp_path / "2").mkdir()
        _, first = convert(tmp_path / "1", data)
        _, second = convert(tmp_path / "2", data)
        assert hashlib.sha256(first.read_bytes()).digest() == hashlib.sha256(second.read_bytes()).digest()

    def test_jpeg_with_large_metadata_before_its_frame_header(self, tmp_path: Path) -> None:
        data = jpeg(frame(0))
        app = b"".join(b"\xff\xe2" + (65535).to_bytes(2, "big") + b"\x00" * 65533 for _ in range(3))  # 3 APP2
        info, video = convert(tmp_path, make_zip([("0.jpg", data[:2] + app + data[2:])]))
        assert (info.width, info.height) == (W, H)
        np.testing.assert_array_equal(read_all(video)[0], decoded(data, tmp_path))

    def test_one_decoded_frame_at_a_time(self) -> None:
        """Frames are decoded as they are asked for: frame 0 comes before frame 2 (corrupt) is touched."""
        corrupt = bytearray(png(frame(2)))
        corrupt[len(corrupt) // 2] ^= 0xFF
        data = make_zip([("0.png", png(frame(0))), ("1.png", png(frame(1))), ("2.png", bytes(corrupt))])
        with FrameArchive(pyio.BytesIO(data), "zip") as archive:
            frames = archive.frames()
            np.testing.assert_array_equal(next(frames), frame(0))
            np.testing.assert_array_equal(next(frames), frame(1))
            with pytest.raises(FrameArchiveError, match=r"'2\.png': the PNG image cannot be decoded"):
                next(frames)

    def test_frame_size_is_checked_before_decoding(self, tmp_path: Path) -> None:
        info, _ = convert(tmp_path, make_zip([("0.png", png(frame(0)))]), frame_size=(W, H))
        assert (info.width, info.height) == (W, H)


def _corrupt_png() -> bytes:
    data = bytearray(png(frame(1)))
    data[len(data) // 2] ^= 0xFF  # inside IDAT: its CRC no longer matches
    return bytes(data)


def _sixteen_bit_png() -> bytes:
    return cv2.imencode(".png", frame(1).astype(np.uint16) * 257)[1].tobytes()


REFUSED: list[object] = [
    pytest.param(
        [("0.png", png(frame(0))), ("frame.png", png(frame(1)))], "'frame.png' has no frame number", id="no-number"
    ),
    pytest.param(
        [("a/1.png", png(frame(0))), ("b/001.png", png(frame(1)))],
        "members 'a/1.png' and 'b/001.png' both have frame number 1",
        id="duplicate-number",
    ),
    pytest.param(
        [("0.png", png(frame(0))), ("notes.txt", b"hello")], "'notes.txt' is not a PNG or JPEG image", id="text-file"
    ),
    pytest.param(
        [("0.png", png(frame(0))), ("1.png", b"GIF89a" + b"\x00" * 40)], "'1.png' is not a PNG or JPEG", id="gif"
    ),
    pytest.param(
        [("0.png", png(frame(0))), ("1.png", png(frame(1, w=W + 1)))],
        f"'1.png' is {W + 1}x{H} pixels but member '0.png' is {W}x{H}: every frame must have the same size",
        id="mixed-sizes",
    ),
    pytest.param(
        [("0.png", png(frame(0))), ("1.png", _corrupt_png())],
        "'1.png': the PNG image cannot be decoded",
        id="corrupt-png",
    ),
    pytest.param([("0.jpg", jpeg(frame(0))[:200])], "'0.jpg': the JPEG image cannot be decoded", id="cut-jpeg"),
    pytest.param([("0.png", png(frame(0))[:20])], "'0.png': a PNG without its header", id="cut-png-header"),
    pytest.param([("0.png", _sixteen_bit_png())], "'0.png' is a 16-bit PNG", id="16-bit"),
    pytest.param([], "holds no PNG or JPEG frame", id="empty"),
    pytest.param(
        [(".hidden.png", png(frame(0))), ("__MACOSX/._0.png", b"x")],
        "no PNG or JPEG frame (only 2 folders or hidden and system files)",
        id="only-junk",
    ),
]


class TestRefused:
    @pytest.mark.parametrize(("members", "says"), REFUSED)
    @pytest.mark.parametrize("pack", [make_zip, make_tar], ids=["zip", "tar"])
    def test_bad_archive(
        self, tmp_path: Path, members: list[tuple[str, bytes]], says: str, pack: Callable[..., bytes]
    ) -> None:
        with pytest.raises(FrameArchiveError) as caught:
            convert(tmp_path, pack(members))
        assert says in str(caught.value), str(caught.value)
        assert str(caught.value).startswith(f"{tmp_path / 'upload.part'}: ")
        self._nothing_written(tmp_path)

    def test_member_is_named_in_the_error(self, tmp_path: Path) -> None:
        with pytest.raises(FrameArchiveError) as caught:
            convert(tmp_path, make_zip([("0.png", png(frame(0))), ("notes.txt", b"x")]))
        assert caught.value.member == "notes.txt"

    def test_size_other_than_expected(self, tmp_path: Path) -> None:
        members = [("0.png", png(frame(0))), ("1.png", png(frame(1)))]
        with pytest.raises(
            FrameSizeMismatch,
            match=rf"frames are {W}x{H} pixels \(member '0.png' and every other\), but they must be 64x48",
        ):
            convert(tmp_path, make_zip(members), frame_size=(64, 48))
        self._nothing_written(tmp_path)

    def test_the_frame_of_another_size_is_named(self, tmp_path: Path) -> None:
        """With an expected size, the odd one out is the frame that does not have it, first or not."""
        members = [("0.png", png(frame(0, w=W + 1))), ("1.png", png(frame(1))), ("2.png", png(frame(2)))]
        with pytest.raises(
            FrameArchiveError, match=rf"member '0.png' is {W + 1}x{H} pixels but member '1.png'"
        ) as caught:
            convert(tmp_path, make_zip(members), frame_size=(W, H))
        assert caught.value.member == "0.png"

    def test_symbolic_link_in_a_tar(self, tmp_path: Path) -> None:
        buf = pyio.BytesIO()
        with tarfile.open(fileobj=buf, mode="w") as t:
            link = tarfile.TarInfo("1.png")
            link.type, link.linkname = tarfile.SYMTYPE, "/etc/passwd"
            t.addfile(link)
        with pytest.raises(FrameArchiveError, match=r"'1\.png' is a symbolic link, not an image"):
            convert(tmp_path, buf.getvalue())

    def test_cut_short_zip(self, tmp_path: Path) -> None:
        data = make_zip([(f"{n}.png", png(frame(n))) for n in range(3)])
        with pytest.raises(FrameArchiveError, match=r"the zip archive cannot be read .*cut short"):
            convert(tmp_path, data[: len(data) - 30])
        self._nothing_written(tmp_path)

    def test_not_an_archive(self, tmp_path: Path) -> None:
        with pytest.raises(FrameArchiveError, match="not a zip or tar archive"):
            convert(tmp_path, png(frame(0)))

    def test_bad_fps(self, tmp_path: Path) -> None:
        with pytest.raises(VideoError, match="fps must be a positive number"):
            convert(tmp_path, make_zip([("0.png", png(frame(0)))]), fps=0)

    @staticmethod
    def _nothing_written(tmp_path: Path) -> None:
        assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []


class TestLimits:
    """Decompression bombs are refused on what the archive declares, before its bytes are read."""

    def test_too_many_members(self, tmp_path: Path) -> None:
        members = [(f"{n}.png", png(frame(n))) for n in range(4)]
        with pytest.raises(FrameArchiveTooLarge, match="more than 3 entries") as caught:
            convert(tmp_path, make_zip(members), limits=FrameArchiveLimits(max_members=3))
        assert (caught.value.limit, caught.value.unit) == (3, "entries")

    @pytest.mark.parametrize("pack", [make_zip, make_tar], ids=["zip", "tar"])
    def test_too_many_junk_entries(self, tmp_path: Path, pack: Callable[..., bytes]) -> None:
        """Entries are counted before the zip's central directory is read, whatever they hold."""
        members = [(f".junk{n}", b"") for n in range(50)]
        with pytest.raises(FrameArchiveTooLarge, match="more than 10 entries"):
            convert(tmp_path, pack(members), limits=FrameArchiveLimits(max_members=10))

    def test_zip_bomb(self, tmp_path: Path) -> None:
        bomb = png(frame(0)) + b"\x00" * (8 * 1024 * 1024)  # 8 MiB that deflate to a few kB
        data = make_zip([("0.png", bomb)])
        assert len(data) < 100_000
        limits = FrameArchiveLimits(max_image_bytes=1024 * 1024)
        with pytest.raises(FrameArchiveTooLarge, match="more than 1048576 bytes uncompressed") as caught:
            convert(tmp_path, data, limits=limits)
        assert caught.value.limit == 1024 * 1024

    def test_one_member_too_large(self, tmp_path: Path) -> None:
        limits = FrameArchiveLimits(max_member_bytes=100)
        with pytest.raises(FrameArchiveTooLarge, match=r"'0\.png' holds .* bytes, more than .* limit of 100"):
            convert(tmp_path, make_zip([("0.png", png(frame(0)))]), limits=limits)

    def test_gzip_bomb(self, tmp_path: Path) -> None:
        bomb = png(frame(0)) + b"\x00" * (8 * 1024 * 1024)
        limits = FrameArchiveLimits(max_image_bytes=1024 * 1024, max_members=10)
        with pytest.raises(FrameArchiveTooLarge, match=r"more than 1048576 bytes uncompressed .* member '0\.png'"):
            convert(tmp_path, make_tar([("0.png", bomb)], mode="w:gz"), limits=limits)
        assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "upload.part"]

    def test_a_gzipped_tar_is_refused_at_the_header_that_passes_a_limit(self) -> None:
        """Inflating stops at the member whose declared size passes the limit, before its bytes."""
        bomb = png(frame(0)) + b"\x00" * (64 * 1024 * 1024)
        data = make_tar([("0.png", png(frame(0))), ("1.png", bomb), ("2.png", png(frame(2)))], mode="w:gz")
        assert len(data) < 200_000
        limits = FrameArchiveLimits(max_member_bytes=1024 * 1024)
        scratch = pyio.BytesIO()
        with pytest.raises(
            FrameArchiveTooLarge, match=rf"'1\.png' holds {len(bomb)} bytes, .* limit of 1048576 bytes for one file"
        ) as caught:
            FrameArchive(pyio.BytesIO(data), "tar.gz", limits=limits, scratch=scratch)
        assert (caught.value.limit, caught.value.member) == (1024 * 1024, "1.png")
        assert len(scratch.getvalue()) < 2 * 1024 * 1024  # the tar up to 1.png's header, and a chunk of inflating

    def test_skipped_junk_is_held_to_the_limit_of_one_file(self) -> None:
        """Skipping a member of a gzipped tar inflates it: junk may not be a bomb either."""
        members = [("__MACOSX/._0.png", bytes(64 * 1024 * 1024)), ("0.png", png(frame(0)))]
        scratch = pyio.BytesIO()
        with pytest.raises(FrameArchiveTooLarge, match=r"'__MACOSX/\._0\.png' holds 67108864 bytes"):
            FrameArchive(
                pyio.BytesIO(make_tar(members, mode="w:gz")),
                "tar.gz",
                limits=FrameArchiveLimits(max_member_bytes=1024 * 1024),
                scratch=scratch,
            )
        assert len(scratch.getvalue()) < 2 * 1024 * 1024

    def test_a_tar_member_of_an_impossible_size_is_a_frame_archive_error(self) -> None:
        data = bytearray(make_tar([("._junk", b""), ("0.png", png(frame(0)))], fmt=tarfile.GNU_FORMAT))
        data[124:136] = b"\x80" + (2**80).to_bytes(11, "big")  # base-256 size field of the first header
        data[148:156] = b"        "
        data[148:155] = f"{sum(data[:512]):06o}\x00".encode()  # its checksum again
        with pytest.raises(FrameArchiveError):
            FrameArchive(pyio.BytesIO(bytes(data)), "tar", limits=FrameArchiveLimits(max_member_bytes=2**90))

    def test_a_gzipped_tar_stops_at_its_first_member_that_is_no_image(self) -> None:
        members = [(f"{n}.png", bytes(1024 * 1024)) for n in range(20)]
        scratch = pyio.BytesIO()
        with pytest.raises(FrameArchiveError, match=r"member '0\.png' is not a PNG or JPEG image"):
            FrameArchive(pyio.BytesIO(make_tar(members, mode="w:gz")), "tar.gz", scratch=scratch)
        assert len(scratch.getvalue()) < 3 * 1024 * 1024  # not the 20 MiB of the whole tar

    def test_headers_are_counted_in_what_a_gzipped_tar_unpacks_to(self) -> None:
        """pax headers are not frames: only the limit on all that the tar unpacks to bounds them."""
        limits = FrameArchiveLimits(max_member_bytes=1024 * 1024, max_image_bytes=2 * 1024 * 1024, max_members=5)
        buf = pyio.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:gz", format=tarfile.PAX_FORMAT) as t:
            for n in range(4):
                data = png(frame(n))
                info = tarfile.TarInfo(f"{n}.png")
                info.size, info.pax_headers = len(data), {"comment": "x" * (900 * 1024)}
                t.addfile(info, pyio.BytesIO(data))
        limit = 2 * 1024 * 1024 + 5 * 2048
        with pytest.raises(
            FrameArchiveTooLarge, match=f"unpacks to more than {limit} bytes: .* limit of 2097152 bytes"
        ):
            FrameArchive(pyio.BytesIO(buf.getvalue()), "tar.gz", limits=limits, scratch=pyio.BytesIO())

    @pytest.mark.parametrize("mode", ["w", "w:gz"], ids=["tar", "tar.gz"])
    def test_a_tar_header_larger_than_a_frame_is_never_read(self, mode: str) -> None:
        """tarfile reads a pax header whole, into memory: one of gigabytes is refused before it is read."""
        buf = pyio.BytesIO()
        with tarfile.open(fileobj=buf, mode=mode, format=tarfile.PAX_FORMAT) as t:  # type: ignore[call-overload]
            data = png(frame(0))
            info = tarfile.TarInfo("0.png")
            info.size, info.pax_headers = len(data), {"comment": "x" * (3 * 1024 * 1024)}
            t.addfile(info, pyio.BytesIO(data))
        buf.seek(0)
        limits = FrameArchiveLimits(max_member_bytes=1024 * 1024)
        with pytest.raises(FrameArchiveTooLarge, match="header of more than 1049088 bytes"):
            FrameArchive(buf, "tar" if mode == "w" else "tar.gz", limits=limits, scratch=pyio.BytesIO())

    def test_a_zip_member_never_delivers_more_than_its_directory_declares(self, tmp_path: Path) -> None:
        """The central directory's sizes are checked first; a member whose data inflates further is cut there."""
        image = png(frame(0))
        data = bytearray(make_zip([("0.png", image + b"\x00" * (8 * 1024 * 1024))]))
        directory = data.rindex(b"PK\x01\x02")
        data[directory + 24 : directory + 28] = len(image).to_bytes(4, "little")  # uncompressed size
        with pytest.raises(FrameArchiveError, match=r"cannot be read from the archive .*CRC"):
            convert(tmp_path, bytes(data))

    def test_decoded_pixels(self, tmp_path: Path) -> None:
        """A 1 x 1 PNG can declare 60000 x 60000 pixels: the header is read, not decoded."""
        members = [(f"{n}.png", png(frame(n))) for n in range(3)]
        limits = FrameArchiveLimits(max_pixel_bytes=2 * W * H * 3)
        with pytest.raises(FrameArchiveTooLarge, match=f"3 frames of {W}x{H} pixels decode to {3 * W * H * 3} bytes"):
            convert(tmp_path, make_zip(members), limits=limits)

    def test_huge_declared_size_is_refused_before_decoding(self, tmp_path: Path) -> None:
        data = bytearray(png(frame(0)))
        data[16:24] = (60000).to_bytes(4, "big") + (60000).to_bytes(4, "big")  # IHDR width, height
        with pytest.raises(FrameSizeMismatch, match="60000x60000 pixels"):
            convert(tmp_path, make_zip([("0.png", bytes(data))]), frame_size=(W, H))


class TestWriteLossless:
    def test_round_trip_of_an_odd_size(self, tmp_path: Path) -> None:
        path = tmp_path / "v.mkv"
        io.write_lossless_video(path, (frame(i) for i in range(3)), fps=10)
        info = io.probe_video(path)
        assert (info.width, info.height, info.frame_count) == (W, H, 3)
        for i, image in io.read_frames(path, [0, 1, 2]).items():
            np.testing.assert_array_equal(image, frame(i))

    @pytest.mark.parametrize(
        ("frames", "says"),
        [
            ([], "no frames to write"),
            ([np.zeros((H, W), np.uint8)], "frames must be RGB uint8"),
            ([frame(0), frame(1, w=W + 2)], "frame 1 is uint8"),
        ],
        ids=["none", "grey", "changing-shape"],
    )
    def test_bad_frames(self, tmp_path: Path, frames: list[np.ndarray], says: str) -> None:
        with pytest.raises(VideoError, match=says):
            io.write_lossless_video(tmp_path / "v.mkv", frames, fps=25)
        assert list(tmp_path.iterdir()) == []
