"""Zip and tar archives of numbered PNG/JPEG frames, read member by member from a file object.

Nothing is extracted: a member's bytes go from the archive to the image decoder, and its
name only gives the frame's number and names it in messages, so a name such as
`../../etc/0001.png` is harmless by construction. Frames are ordered by the last run of
digits in their file name (`frame_000123.png` is 123, `12.jpg` is 12); folders and junk
(`__MACOSX/`, hidden dot files, `Thumbs.db`, `desktop.ini`) are skipped, anything else
that is not a PNG or JPEG is refused. `ssts_engine.io.convert_frame_archive` makes the
frames a lossless video.
"""

from __future__ import annotations

import gzip
import io
import lzma
import re
import tarfile
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from types import TracebackType
from typing import IO, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from .errors import FrameArchiveError, FrameArchiveTooLarge, FrameSizeMismatch

ArchiveFormat = Literal["zip", "tar", "tar.gz"]
Image = NDArray[np.uint8]

MiB = 1024 * 1024
GiB = 1024 * MiB
# Enough of a file's start to tell a zip, a tar and a gzipped tar apart.
SNIFF_BYTES = 4096

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8\xff"
_JUNK_NAMES = frozenset({"thumbs.db", "desktop.ini"})
# SOF markers give a JPEG's size; C4 (DHT), C8 (JPG) and CC (DAC) share the range but are not SOFs.
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_JPEG_NO_LENGTH = frozenset({0x01, *range(0xD0, 0xD9)})
# What is read of each member to find its size: a PNG's is in its first 33 bytes, a JPEG's
# SOF comes after its EXIF, ICC and XMP segments (64 KiB each at most), usually within the first.
_HEAD_BYTES = 64 * 1024
_JPEG_HEADER_SCAN = 4 * MiB
# tar pads an archive to a record of 10 KiB by default (-b 20); -b 128 makes 64 KiB.
_EMPTY_TAR_MAX_BYTES = 64 * 1024
# An int() of more digits is refused by Python; no frame count comes near it.
_MAX_NUMBER_DIGITS = 15
# A zip's central directory entry is 46 bytes, its name and extra fields (a long name is 200).
_ZIP_DIRECTORY_BYTES_PER_MEMBER = 1024
# Each tar member costs a 512-byte header and up to 511 bytes of padding, a long name more.
_TAR_OVERHEAD_PER_MEMBER = 2048
_SHOWN_NAME_CHARS = 200

# What the archive readers raise on a broken or unsupported archive.
_READ_ERRORS = (
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    tarfile.TarError,
    gzip.BadGzipFile,
    zlib.error,
    lzma.LZMAError,
    EOFError,
    OSError,
    OverflowError,  # a tar header's size or offset past what a file can seek to
    NotImplementedError,
    RuntimeError,  # zipfile: an encrypted member
    ValueError,
)


@dataclass(frozen=True)
class FrameArchiveLimits:
    """What an archive may unpack to: the guard against decompression bombs.

    Attributes:
        max_members: entries of any kind (frames, folders, junk); each costs memory while listing.
        max_image_bytes: the image members' total size, uncompressed (as the archive declares
            it; the zip and tar readers never deliver more than declared).
        max_member_bytes: one member's size, uncompressed (frames, and the junk that is skipped).
        max_pixel_bytes: the decoded frames' total, width x height x 3 bytes each (about the
            size of the lossless video at worst), checked before any frame is decoded.
    """

    max_members: int = 200_000
    max_image_bytes: int = 16 * GiB
    max_member_bytes: int = 256 * MiB
    max_pixel_bytes: int = 64 * GiB


@dataclass(frozen=True)
class FrameArchiveInfo:
    """What listing the archive found. Frame i is the i-th image in order of its name's number.

    Attributes:
        format: "zip", "tar" or "tar.gz".
        frame_count: the image members.
        width, height: the frames' size in pixels.
        skipped: folders and junk entries that were skipped.
        first_name, last_name: the member names of frames 0 and frame_count - 1 (printable, shortened).
        first_number, last_number: the numbers in those names.
    """

    format: ArchiveFormat
    frame_count: int
    width: int
    height: int
    skipped: int
    first_name: str
    last_name: str
    first_number: int
    last_number: int

    @property
    def missing_numbers(self) -> int:
        """Numbers between the first and the last that no frame has (gaps in the numbering)."""
        return self.last_number - self.first_number + 1 - self.frame_count


@dataclass(frozen=True)
class _Member:
    name: str
    number: int
    size: int
    entry: zipfile.ZipInfo | tarfile.TarInfo


def sniff_archive(head: bytes, size: int | None = None) -> ArchiveFormat | None:
    """The archive format of a file from its first bytes (`SNIFF_BYTES` of them), or None.

    By content, never by file name: a zip starts with a local header (or, empty, with the
    end of its central directory), a tar has `ustar` at offset 257, a gzipped tar is a
    gzip stream whose content is one. An empty tar is only zero blocks, which tar pads to
    10 KiB: a file of `size` at most `_EMPTY_TAR_MAX_BYTES` that starts with zeros is one
    (a large file of zeros is a broken video, not an empty tar).
    """
    if head.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        return "zip"
    if head[257:262] == b"ustar":
        return "tar"
    if size is not None and 1024 <= size <= _EMPTY_TAR_MAX_BYTES and size % 512 == 0 and not head.strip(b"\x00"):
        return "tar"
    if head.startswith(b"\x1f\x8b"):
        inflate = zlib.decompressobj(16 + zlib.MAX_WBITS)
        try:
            inner = inflate.decompress(head, _EMPTY_TAR_MAX_BYTES + 1)
        except zlib.error:
            return None
        if sniff_archive(inner, len(inner) if inflate.eof else None) == "tar":
            return "tar.gz"
    return None


class FrameArchive:
    """An archive of frames, listed and checked on opening; `frames()` decodes them in order.

    Opening reads every member's header (not its pixels): names without a number,
    duplicate numbers, members that are not PNG or JPEG, frames of another size and the
    limits are refused before any frame is decoded. Use as a context manager.

    Args:
        file: the archive, opened for binary reading and seekable.
        format: as `sniff_archive` found it.
        frame_size: (width, height) every frame must have; None: the first frame's.
        limits: bounds on what the archive may unpack to.
        scratch: an empty seekable binary file for a gzipped tar's content (its members are
            read out of order, which a gzip stream cannot seek cheaply). The content is
            inflated into it only as far as the members are listed, so a limit passed at a
            member's header stops the inflating there.

    Raises:
        FrameArchiveError: the archive cannot be read, or a member is at fault (`member`).
        FrameSizeMismatch: a frame is not `frame_size`.
        FrameArchiveTooLarge: a limit is exceeded.
    """

    def __init__(
        self,
        file: IO[bytes],
        format: ArchiveFormat,
        *,
        frame_size: tuple[int, int] | None = None,
        limits: FrameArchiveLimits = FrameArchiveLimits(),
        scratch: IO[bytes] | None = None,
    ) -> None:
        self._limits = limits
        self._zip: zipfile.ZipFile | None = None
        self._tar: tarfile.TarFile | None = None
        self._source: _TarInput | None = None
        if format == "tar.gz" and scratch is None:
            raise ValueError("a gzipped tar needs a scratch file")
        self._delivered = 0  # image bytes read out in full, as a check on the sizes declared
        try:
            if format == "zip":
                _check_zip_directory(file, limits.max_members)
                self._zip = zipfile.ZipFile(file)
            else:
                self._source = _TarInput(file, limits, gunzip_into=scratch if format == "tar.gz" else None)
                self._tar = tarfile.open(fileobj=self._source, mode="r:")  # noqa: SIM115 (closed by close())
        except FrameArchiveError:
            raise
        except _READ_ERRORS as exc:
            raise FrameArchiveError(f"the {format} archive cannot be read ({_reason(exc)}): is it cut short?") from exc
        try:
            members, skipped = self._list(format)
            self._members = sorted(members, key=lambda m: m.number)
            self.info = self._check(format, skipped, frame_size)
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> FrameArchive:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        if self._zip is not None:
            self._zip.close()
        if self._tar is not None:
            self._tar.close()
        if self._source is not None:
            self._source.close()

    def frames(self) -> Iterator[Image]:
        """Each frame in order as RGB uint8 (H, W, 3), one decoded at a time.

        Greyscale is repeated into the three channels; alpha is dropped; EXIF orientation
        is ignored (the pixel grid is the one stored).

        Raises:
            FrameArchiveError: a member cannot be read or decoded.
        """
        width, height = self.info.width, self.info.height
        for member in self._members:
            data = self._read(member, None)
            self._delivered += len(data)
            if self._delivered > self._limits.max_image_bytes:
                raise _too_many_image_bytes(self._limits, member.name, "read")
            image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
            kind = "PNG" if data.startswith(_PNG_MAGIC) else "JPEG"
            if image is None or image.dtype != np.uint8 or image.shape[:2] != (height, width):
                raise FrameArchiveError(
                    f"member {_shown(member.name)}: the {kind} image cannot be decoded (corrupt or cut short); "
                    "export the frame again",
                    member.name,
                )
            if image.ndim == 2:
                yield cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
            elif image.shape[2] == 4:
                yield cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
            else:
                yield cv2.cvtColor(image, cv2.COLOR_BGR2RGB)

    def _list(self, format: ArchiveFormat) -> tuple[list[_Member], int]:
        members: list[_Member] = []
        skipped = 0
        numbers: dict[int, str] = {}
        image_bytes = 0
        for count, (name, entry, kind) in enumerate(self._entries(), start=1):
            if count > self._limits.max_members:
                raise FrameArchiveTooLarge(
                    f"the archive has more than {self._limits.max_members} entries, this server's limit on "
                    f"entries (reached at member {_shown(name)}); send fewer frames per upload",
                    self._limits.max_members,
                    unit="entries",
                )
            size = entry.file_size if isinstance(entry, zipfile.ZipInfo) else entry.size
            if kind == "file":
                # Junk too: skipping a member of a gzipped tar means inflating it.
                self._check_member_size(name, size)
            if kind == "dir" or _is_junk(name):
                skipped += 1
                continue
            member = self._frame_member(name, entry, kind, size)
            image_bytes += size
            if image_bytes > self._limits.max_image_bytes:
                raise _too_many_image_bytes(self._limits, name, "declared")
            if member.number in numbers:
                raise FrameArchiveError(
                    f"members {_shown(numbers[member.number])} and {_shown(name)} both have frame number "
                    f"{member.number}; each frame's file name must carry its own number",
                    name,
                )
            numbers[member.number] = name
            # Here, in archive order: a gzipped tar is inflated no further than the first member that is no image.
            _require_image(self._read(member, len(_PNG_MAGIC)), _shown(name), name)
            members.append(member)
        if not members:
            what = f" (only {skipped} folders or hidden and system files)" if skipped else ""
            raise FrameArchiveError(
                f"the {format} archive holds no PNG or JPEG frame{what}; put the numbered frames in it"
            )
        return members, skipped

    def _check_member_size(self, name: str, size: int) -> None:
        if size > self._limits.max_member_bytes:
            raise FrameArchiveTooLarge(
                f"member {_shown(name)} holds {size} bytes, more than this server's limit of "
                f"{self._limits.max_member_bytes} bytes for one file of the archive",
                self._limits.max_member_bytes,
                name,
            )

    def _frame_member(self, name: str, entry: zipfile.ZipInfo | tarfile.TarInfo, kind: str, size: int) -> _Member:
        """The entry as a frame: a regular file whose name carries a number."""
        shown = _shown(name)
        if kind != "file":
            raise FrameArchiveError(
                f"member {shown} is a {kind}, not an image; the archive must hold only numbered PNG or JPEG "
                "frames (store the files themselves, e.g. tar --dereference --hard-dereference)",
                name,
            )
        try:
            number = _frame_number(name)
        except FrameArchiveError:
            # notes.txt has no number either: say what is really wrong with it.
            _require_image(self._read(_Member(name, -1, size, entry), 16), shown, name)
            raise
        return _Member(name, number, size, entry)

    def _entries(self) -> Iterator[tuple[str, zipfile.ZipInfo | tarfile.TarInfo, str]]:
        """(name, entry, kind) in archive order; kind is "file", "dir" or what else the entry is."""
        try:
            if self._zip is not None:
                for info in self._zip.infolist():
                    yield info.filename, info, "dir" if info.is_dir() else "file"
            elif self._tar is not None:
                while (member := self._tar.next()) is not None:
                    yield member.name, member, _tar_kind(member)
        except FrameArchiveError:
            raise
        except _READ_ERRORS as exc:
            raise FrameArchiveError(f"the archive cannot be read ({_reason(exc)}): is it cut short?") from exc

    def _check(self, format: ArchiveFormat, skipped: int, frame_size: tuple[int, int] | None) -> FrameArchiveInfo:
        """Every member's image header: PNG or JPEG, 8 bits, all of one size, `frame_size` if given."""
        first = self._members[0]
        expected: tuple[int, int] | None = None
        for member in self._members:
            head = self._read(member, _HEAD_BYTES)
            try:
                size = _image_size(head, _shown(member.name), member.name)
            except FrameArchiveError:
                if len(head) < _HEAD_BYTES:
                    raise
                size = _image_size(self._read(member, _JPEG_HEADER_SCAN), _shown(member.name), member.name)
            if expected is None:
                expected = size
            elif size != expected:
                # Name as the odd one out the frame that is not the expected size, when that is known.
                odd, odd_size, other, other_size = member, size, first, expected
                if frame_size is not None and size == frame_size:
                    odd, odd_size, other, other_size = first, expected, member, size
                raise FrameArchiveError(
                    f"member {_shown(odd.name)} is {_wxh(odd_size)} pixels but member {_shown(other.name)} is "
                    f"{_wxh(other_size)}: every frame must have the same size",
                    odd.name,
                )
        if frame_size is not None and expected != frame_size:
            assert expected is not None
            raise FrameSizeMismatch(
                f"frames are {_wxh(expected)} pixels (member {_shown(first.name)} and every other), but they must be "
                f"{_wxh(frame_size)}",
                first.name,
            )
        assert expected is not None
        width, height = expected
        pixel_bytes = len(self._members) * width * height * 3
        if pixel_bytes > self._limits.max_pixel_bytes:
            raise FrameArchiveTooLarge(
                f"the archive's {len(self._members)} frames of {width}x{height} pixels decode to {pixel_bytes} bytes, "
                f"more than this server's limit of {self._limits.max_pixel_bytes}; send fewer frames per upload",
                self._limits.max_pixel_bytes,
            )
        last = self._members[-1]
        return FrameArchiveInfo(
            format=format,
            frame_count=len(self._members),
            width=width,
            height=height,
            skipped=skipped,
            first_name=_printable(first.name),
            last_name=_printable(last.name),
            first_number=first.number,
            last_number=last.number,
        )

    def _read(self, member: _Member, limit: int | None) -> bytes:
        """The member's bytes (its first `limit` of them), never more than it declares."""
        # One byte more than declared tells a member that inflates past its declared size.
        wanted = member.size + 1 if limit is None else min(limit, member.size + 1)
        try:
            if self._zip is not None:
                assert isinstance(member.entry, zipfile.ZipInfo)
                with self._zip.open(member.entry) as stream:
                    data = stream.read(wanted)
            else:
                assert self._tar is not None and isinstance(member.entry, tarfile.TarInfo)
                member_file = self._tar.extractfile(member.entry)
                assert member_file is not None  # a regular file
                with member_file:
                    data = member_file.read(wanted)
        except FrameArchiveError:
            raise
        except _READ_ERRORS as exc:
            raise FrameArchiveError(
                f"member {_shown(member.name)} cannot be read from the archive ({_reason(exc)}); "
                "make the archive again",
                member.name,
            ) from exc
        if len(data) > member.size:
            raise FrameArchiveError(
                f"member {_shown(member.name)} unpacks to more than the {member.size} bytes its header declares; "
                "make the archive again",
                member.name,
            )
        return data


def _too_many_image_bytes(limits: FrameArchiveLimits, name: str, how: str) -> FrameArchiveTooLarge:
    return FrameArchiveTooLarge(
        f"the archive's frames hold more than {limits.max_image_bytes} bytes uncompressed ({how} up to member "
        f"{_shown(name)}), the limit for this archive's frames together (images barely compress, so an archive "
        "that inflates far past its own size is refused); send fewer frames per upload, as PNG or JPEG files",
        limits.max_image_bytes,
        name,
    )


class _TarInput:
    """The file tarfile reads: a tar, or a gzipped tar inflated into `gunzip_into` only as far as it is read.

    Inflating stops at the frames' limit plus tar's own headers and padding. A single read
    of more than one frame's limit is refused: tarfile reads a pax or GNU long-name header
    whole, and one can declare gigabytes.
    """

    def __init__(self, file: IO[bytes], limits: FrameArchiveLimits, *, gunzip_into: IO[bytes] | None) -> None:
        self._file = file
        self._scratch = gunzip_into
        self._gzip = None if gunzip_into is None else gzip.GzipFile(fileobj=file, mode="rb")
        self._inflated = 0  # bytes of the tar in the scratch file
        self._position = 0 if gunzip_into is not None else file.tell()
        self._max_read = limits.max_member_bytes + tarfile.BLOCKSIZE
        self._max_images = limits.max_image_bytes
        self._max_inflated = limits.max_image_bytes + limits.max_members * _TAR_OVERHEAD_PER_MEMBER

    def read(self, size: int = -1, /) -> bytes:
        if size < 0 or size > self._max_read:
            raise FrameArchiveTooLarge(
                f"the tar holds an entry or header of more than {self._max_read} bytes, past this server's limit "
                f"of {self._max_read - tarfile.BLOCKSIZE} bytes for one frame; send the frames as plain files",
                self._max_read - tarfile.BLOCKSIZE,
            )
        if self._gzip is None or self._scratch is None:
            data = self._file.read(size)
        else:
            self._inflate_to(self._position + size)
            self._scratch.seek(self._position)
            data = self._scratch.read(max(0, min(size, self._inflated - self._position)))
        self._position += len(data)
        return data

    def seek(self, offset: int, whence: int = io.SEEK_SET, /) -> int:
        if self._gzip is None:
            self._position = self._file.seek(offset, whence)
        elif whence == io.SEEK_END:
            raise io.UnsupportedOperation("a gzipped tar is read from its start")
        else:
            self._position = offset if whence == io.SEEK_SET else self._position + offset
        return self._position

    def tell(self) -> int:
        return self._position

    def write(self, data: bytes, /) -> int:
        raise io.UnsupportedOperation("the archive is read only")

    def close(self) -> None:
        """Close the gzip reader; the file and the scratch file belong to the caller."""
        if self._gzip is not None:
            self._gzip.close()

    def _inflate_to(self, end: int) -> None:
        assert self._gzip is not None and self._scratch is not None
        self._scratch.seek(self._inflated)
        while self._inflated < end and (chunk := self._gzip.read(MiB)):
            self._inflated += len(chunk)
            if self._inflated > self._max_inflated:
                raise FrameArchiveTooLarge(
                    f"the gzipped tar unpacks to more than {self._max_inflated} bytes: this server's limit of "
                    f"{self._max_images} bytes for all frames together, uncompressed, and tar's headers; "
                    "send fewer frames per upload",
                    self._max_images,
                )
            self._scratch.write(chunk)


def _check_zip_directory(file: IO[bytes], max_members: int) -> None:
    """Refuse a central directory of too many entries before `ZipFile` reads it all into memory."""
    # zipfile's own reader of the end record (zip64 included); None: no end record, which ZipFile reports.
    end = zipfile._EndRecData(file)  # type: ignore[attr-defined]
    file.seek(0)
    if end is None:
        return
    entries, size = int(end[zipfile._ECD_ENTRIES_TOTAL]), int(end[zipfile._ECD_SIZE])  # type: ignore[attr-defined]
    if entries > max_members or size > max_members * _ZIP_DIRECTORY_BYTES_PER_MEMBER:
        raise FrameArchiveTooLarge(
            f"the archive has more than {max_members} entries ({entries} declared, a directory of {size} bytes); "
            "send fewer frames per upload",
            max_members,
            unit="entries",
        )


def _tar_kind(member: tarfile.TarInfo) -> str:
    if member.isdir():
        return "dir"
    if member.isreg():
        return "file"
    if member.issym():
        return "symbolic link"
    if member.islnk():
        return "hard link"
    return "device or pipe"


def _is_junk(name: str) -> bool:
    """Folders and files that archivers and desktops add: `__MACOSX/`, dot files, Thumbs.db."""
    parts = [p for p in name.replace("\\", "/").split("/") if p not in ("", ".", "..")]
    if not parts:
        return True
    return any(p == "__MACOSX" or p.startswith(".") for p in parts) or parts[-1].lower() in _JUNK_NAMES


def _frame_number(name: str) -> int:
    """The last run of ASCII digits in the file name without its folders and extension."""
    base = name.replace("\\", "/").rsplit("/", 1)[-1]
    stem = base.rsplit(".", 1)[0] if "." in base else base
    runs = re.findall(r"[0-9]+", stem)
    if not runs:
        raise FrameArchiveError(
            f"member {_shown(name)} has no frame number in its name; name each frame by its number, "
            "e.g. frame_000123.png or 123.jpg",
            name,
        )
    digits = runs[-1].lstrip("0") or "0"
    if len(digits) > _MAX_NUMBER_DIGITS:
        raise FrameArchiveError(
            f"member {_shown(name)}: the frame number {runs[-1][:20]}... has more than {_MAX_NUMBER_DIGITS} digits",
            name,
        )
    return int(digits)


def _image_size(head: bytes, shown: str, name: str) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR or a JPEG's SOF, before anything is decoded."""
    if head.startswith(_PNG_MAGIC):
        if len(head) < 26 or head[12:16] != b"IHDR":
            raise FrameArchiveError(f"member {shown}: a PNG without its header (cut short?)", name)
        width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
        depth = head[24]
        if depth > 8:
            raise FrameArchiveError(
                f"member {shown} is a {depth}-bit PNG; frames are read as 8-bit RGB: convert it to 8 bits per channel",
                name,
            )
        return width, height
    _require_image(head, shown, name)
    return _jpeg_size(head, shown, name)


def _require_image(head: bytes, shown: str, name: str) -> None:
    if not head.startswith((_PNG_MAGIC, _JPEG_MAGIC)):
        raise FrameArchiveError(
            f"member {shown} is not a PNG or JPEG image; the archive must hold only numbered PNG or JPEG frames "
            "(remove other files)",
            name,
        )


def _jpeg_size(head: bytes, shown: str, name: str) -> tuple[int, int]:
    i = 2
    while i + 4 <= len(head):
        if head[i] != 0xFF:
            break
        marker = head[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _JPEG_NO_LENGTH:
            i += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image, start of scan: no SOF came first
            break
        length = int.from_bytes(head[i + 2 : i + 4], "big")
        if marker in _JPEG_SOF and length >= 8 and i + 9 <= len(head):
            precision = head[i + 4]
            height, width = int.from_bytes(head[i + 5 : i + 7], "big"), int.from_bytes(head[i + 7 : i + 9], "big")
            if precision != 8:
                raise FrameArchiveError(
                    f"member {shown} is a {precision}-bit JPEG; frames are read as 8-bit RGB: save it with 8 bits",
                    name,
                )
            return width, height
        i += 2 + length
    raise FrameArchiveError(f"member {shown}: a JPEG without a readable frame header (corrupt or cut short?)", name)


def _wxh(size: tuple[int, int]) -> str:
    return f"{size[0]}x{size[1]}"


def _printable(name: str) -> str:
    text = "".join(c if c.isprintable() else "?" for c in name)
    return text if len(text) <= _SHOWN_NAME_CHARS else text[: _SHOWN_NAME_CHARS - 3] + "..."


def _shown(name: str) -> str:
    return repr(_printable(name))


def _reason(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
