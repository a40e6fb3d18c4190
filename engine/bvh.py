"""BVH (Biovision hierarchy) files: a tolerant reader with line-numbered errors, and a writer."""

# Conventions: Euler angles in the file are degrees, intrinsic, applied in channel order
# ('Zrotation Xrotation Yrotation' = Rz·Rx·Ry). Position channels give the joint's local
# translation itself (they replace its OFFSET; an axis without a channel keeps the OFFSET
# value). For the root that translation is `Motion.root_positions`; for other joints with
# position channels it is `Motion.translations`.

from __future__ import annotations

import errno
import os
import re
import stat
import warnings
from pathlib import Path

import numpy as np

from . import quat
from .motion import Motion
from .skeleton import POSITION_CHANNELS, Skeleton
from .text import quoted

ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
_CANONICAL_CHANNEL = {c.lower(): c for c in POSITION_CHANNELS + ROTATION_CHANNELS}
_AXIS = {"X": 0, "Y": 1, "Z": 2}
MAX_DEPTH = 200  # joints nested deeper than this are refused (real rigs nest 5-30 deep)
MAX_JOINTS = 2000  # more joints than this are refused (real rigs have 20-300)
MAX_HIERARCHY_BYTES = 8_000_000  # the text before MOTION: 2,000 joints nested 200 deep fit in a quarter of it
MAX_BLANK_LINES = 1000  # blank lines between MOTION, Frames: and Frame Time: (exporters write none)
MAX_OFFSET = 1e6  # a bone longer than this many units (a kilometre in millimetres) is no rig
MAX_CHANNEL_VALUE = 1e7  # a position (ten kilometres in millimetres) or an angle in degrees beyond this is no motion
MAX_NAME_LENGTH = 256  # characters of a joint name (real rigs: 4-40)
MIN_FRAME_TIME_S = 1e-4  # faster than 10,000 fps is no capture ...
MAX_FRAME_TIME_S = 10.0  # ... and slower than 0.1 fps is no motion


class BVHError(ValueError):
    """A malformed BVH file; `line` is 1-based (None when no single line is to blame)."""

    def __init__(self, line: int | None, reason: str):
        self.line = line
        self.reason = reason
        super().__init__(f"{line}: {reason}" if line is not None else reason)

    def __str__(self) -> str:
        return f"{self.line}: {self.reason}" if self.line is not None else self.reason


class BVHWarning(UserWarning):
    """Something odd but accepted (e.g. a declared frame count off by one)."""

    def __init__(self, line: int | None, message: str):
        self.line = line
        super().__init__(f"{line}: {message}" if line is not None else message)


# ---------------------------------------------------------------------------- reading


def read_bvh(source: str | Path | None = None, *, scale: float = 1.0, text: str | None = None) -> Motion:
    """Read a BVH file (or `text=` content) into a Motion; offsets and positions are multiplied by `scale`."""
    if text is not None:
        return parse_bvh(text, scale=scale)
    if source is None:
        raise TypeError("read_bvh needs a path or text=")
    if not stat.S_ISREG(os.stat(source).st_mode):  # a FIFO or a device would block, or never end
        raise OSError(errno.EINVAL, "not a regular file", os.fspath(source))
    return _parse(Path(source).read_bytes(), scale)


def parse_bvh(text: str | bytes, scale: float = 1.0) -> Motion:
    """Parse BVH content into a Motion (see the module docstring for the conventions)."""
    return _parse(text.encode("utf-8") if isinstance(text, str) else bytes(text), scale)


_WHOLE_NUMBER = re.compile(r"[+-]?[0-9]+", re.ASCII)
_DECIMAL_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)
# MOTION at the start of a line (after blanks); CRLF, lone CR and LF all end a line.
_MOTION_KEYWORD = re.compile(rb"(?:\A|(?<=[\r\n]))[ \t]*MOTION(?=[ \t\r\n]|\Z)", re.IGNORECASE)
_ONE_LINE = re.compile(rb"[^\r\n]*(?:\r\n|\r|\n|\Z)")


def _parse(data: bytes, scale: float) -> Motion:
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"scale must be a positive number, got {scale!r}")
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    # Only the small text before the frames goes through Python strings; the frames stay bytes.
    found = _MOTION_KEYWORD.search(data)
    cut = found.end() if found else len(data)
    if cut > MAX_HIERARCHY_BYTES:  # before any Python string is made of it
        line = data.count(b"\n", 0, MAX_HIERARCHY_BYTES) + 1
        raise BVHError(line, f"the hierarchy runs past {MAX_HIERARCHY_BYTES:,} bytes without MOTION "
                             f"(a rig of {MAX_JOINTS:,} joints needs far less)")
    lines = _decode(data[:cut]).replace("\r\n", "\n").replace("\r", "\n").split("\n")
    pos, header_lines, blank = cut, 0, 0
    while found and pos < len(data) and header_lines < 2:  # the rest of the MOTION line, Frames:, Frame Time:
        line = _ONE_LINE.match(data, pos)
        content = _decode(line.group().rstrip(b"\r\n"))
        if pos == cut:
            lines[-1] += content
        else:
            lines.append(content)
            header_lines += bool(content.strip())
            blank += not content.strip()
            if blank > MAX_BLANK_LINES:
                raise BVHError(len(lines), f"more than {MAX_BLANK_LINES:,} blank lines after MOTION")
        pos = line.end()
    skeleton, motion_line = _parse_hierarchy(lines)
    fps, frames_line, frame_time_line, declared = _parse_motion_header(lines, motion_line)
    values = _parse_frames(data[pos:], frame_time_line + 1, skeleton.channel_count, declared, frames_line)
    return _motion_from_channels(skeleton.scaled(scale) if scale != 1.0 else skeleton, fps, values, scale)


def bvh_text(data: bytes) -> str:
    """The text of a BVH file's bytes, as read_bvh reads them: UTF-8 (a byte-order mark dropped), else Latin-1."""
    return _decode(data[3:] if data.startswith(b"\xef\xbb\xbf") else data)


def _decode(raw: bytes) -> str:
    """UTF-8, or Latin-1 for files from exporters that write names in a legacy code page."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _parse_hierarchy(lines: list[str]) -> tuple[Skeleton, int]:
    """Joints from the HIERARCHY section; returns the skeleton and the 0-based index of the MOTION line."""
    tokens: list[tuple[str, int]] = []  # (token, 1-based line)
    motion_index = None
    started = False
    joints = 0
    for i, line in enumerate(lines):
        words = line.split()
        if not words:
            continue
        head = words[0].upper()
        if not started:
            if head != "HIERARCHY":
                raise BVHError(i + 1, f"expected HIERARCHY, found {quoted(words[0])}")
            started = True
            rest = line.split(None, 1)  # what follows HIERARCHY on its line ('HIERARCHY ROOT Hips') is read on
            if len(rest) < 2:
                continue
            line, words = rest[1], rest[1].split()
            head = words[0].upper()
        if head == "MOTION":
            motion_index = i
            break
        if head in ("ROOT", "JOINT"):
            joints += 1
            if joints > MAX_JOINTS:  # before tokenising the rest of a huge hierarchy
                raise BVHError(i + 1, f"more than {MAX_JOINTS} joints")
            # Joint names may contain spaces ('Bip01 L Thigh'): the name is the rest of the line.
            name = line.strip()[len(words[0]) :].strip()
            brace = name.endswith("{")
            if brace:
                name = name[:-1].rstrip()
            if "{" in name or "}" in name:  # a brace inside a name: no reader (nor our writer) can tell it from one
                raise BVHError(i + 1, f"joint name {quoted(name)} holds a brace")
            tokens.append((head, i + 1))
            tokens.append((name, i + 1))
            if brace:
                tokens.append(("{", i + 1))
            continue
        tokens.extend((w, i + 1) for w in _split_braces(words))
    if not started:
        raise BVHError(None, "empty file: no HIERARCHY")
    if motion_index is None:
        last_line = max(i + 1 for i, line in enumerate(lines) if line.strip())
        _build_skeleton(tokens, last_line, "the end of the file")
        raise BVHError(last_line, "truncated file: no MOTION section after the hierarchy")
    return _build_skeleton(tokens, motion_index + 1, "MOTION"), motion_index


def _split_braces(words: list[str]) -> list[str]:
    out = []
    for w in words:
        if w != "{" and w != "}" and ("{" in w or "}" in w):
            out.extend(p for p in re.split(r"([{}])", w) if p)
        else:
            out.append(w)
    return out


def _number(tok: tuple[str, int] | None, what: str, end_line: int) -> float:
    if tok is None:
        raise BVHError(end_line, f"truncated hierarchy: expected {what}")
    try:
        value = float(tok[0])
    except ValueError:
        raise BVHError(tok[1], f"{what} is not a number: {quoted(tok[0])}") from None
    if not np.isfinite(value):
        raise BVHError(tok[1], f"{what} is not a finite number: {quoted(tok[0])}")
    return value


def _build_skeleton(tokens: list[tuple[str, int]], motion_line: int, end: str) -> Skeleton:
    """Recursive descent over the hierarchy tokens; `motion_line`/`end` locate where the hierarchy stops."""
    names: list[str] = []
    seen: set[str] = set()
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: dict[int, np.ndarray] = {}
    pos = 0

    def take() -> tuple[str, int] | None:
        nonlocal pos
        if pos >= len(tokens):
            return None
        pos += 1
        return tokens[pos - 1]

    def expect(word: str, context: str) -> int:
        tok = take()
        if tok is None:
            raise BVHError(motion_line, f"truncated hierarchy: expected {quoted(word)} {context} before {end}")
        if tok[0].upper() != word.upper():
            raise BVHError(tok[1], f"expected {quoted(word)} {context}, found {quoted(tok[0])}")
        return tok[1]

    def offset(context: str) -> list[float]:
        line = expect("OFFSET", context)
        values = [_number(take(), f"OFFSET {axis} {context}", motion_line) for axis in "xyz"]
        if max(abs(v) for v in values) > MAX_OFFSET:
            raise BVHError(line, f"OFFSET {context} is beyond ±{MAX_OFFSET:g} units")
        return values

    def joint(parent: int, line: int, depth: int) -> None:
        if depth > MAX_DEPTH:
            raise BVHError(line, f"joints nested more than {MAX_DEPTH} deep")
        name_tok = take()
        if name_tok is None or not name_tok[0] or name_tok[0] in "{}":
            raise BVHError(line, "joint without a name")
        name = name_tok[0]
        if len(name) > MAX_NAME_LENGTH:
            raise BVHError(line, f"joint name {quoted(name)} is {len(name)} characters long, at most {MAX_NAME_LENGTH}")
        if name in seen:
            raise BVHError(line, f"duplicate joint name {quoted(name)}")
        if len(names) >= MAX_JOINTS:
            raise BVHError(line, f"more than {MAX_JOINTS} joints")
        seen.add(name)
        context = f"in joint {quoted(name)}"
        expect("{", context)
        index = len(names)
        names.append(name)
        parents.append(parent)
        offsets.append(offset(context))
        tok = take()
        joint_channels: tuple[str, ...] = ()
        if tok is not None and tok[0].upper() == "CHANNELS":
            channels_line = tok[1]
            count_tok = take()
            count = _number(count_tok, f"channel count {context}", motion_line)
            if count != int(count) or count < 0:
                raise BVHError(count_tok[1], f"channel count {context} must be a whole number, got {quoted(count_tok[0])}")
            if count > len(_CANONICAL_CHANNEL):  # three positions and three rotations at most
                raise BVHError(count_tok[1], f"channel count {context} must be 0 to {len(_CANONICAL_CHANNEL)}, "
                                             f"got {quoted(count_tok[0])}")
            chans = []
            for _ in range(int(count)):
                c = take()
                if c is None:
                    raise BVHError(motion_line, f"truncated hierarchy: missing channel names {context}")
                canonical = _CANONICAL_CHANNEL.get(c[0].lower())
                if canonical is None and c[1] != channels_line:
                    raise BVHError(channels_line, f"CHANNELS declares {int(count)} channels {context} but names {len(chans)}")
                if canonical is None:
                    raise BVHError(c[1], f"unknown channel {quoted(c[0])} {context} (declared {int(count)} channels)")
                if canonical in chans:
                    raise BVHError(c[1], f"channel {canonical} repeated {context}")
                chans.append(canonical)
            joint_channels = tuple(chans)
            tok = take()
        channels.append(joint_channels)
        while True:
            if tok is None:
                raise BVHError(motion_line, f"truncated hierarchy: joint {quoted(name)} is not closed with '}}' before {end}")
            word = tok[0].upper()
            if word == "}":
                return
            if word == "JOINT":
                joint(index, tok[1], depth + 1)
            elif word == "END":
                site = take()
                if site is None or site[0].upper() != "SITE":
                    raise BVHError(tok[1], f"expected 'End Site' {context}")
                expect("{", f"in the End Site of {quoted(name)}")
                site_offset = offset(f"in the End Site of {quoted(name)}")
                if index in end_sites:
                    warnings.warn(BVHWarning(tok[1], f"joint {quoted(name)} has more than one End Site; keeping the first"), stacklevel=4)
                else:
                    end_sites[index] = np.array(site_offset)
                expect("}", f"closing the End Site of {quoted(name)}")
            elif word == "ROOT":
                raise BVHError(tok[1], "a second ROOT inside a joint (unbalanced braces?)")
            elif word == "{":
                raise BVHError(tok[1], f"unexpected '{{' {context} (unbalanced braces)")
            elif word in ("OFFSET", "CHANNELS"):
                raise BVHError(tok[1], f"{tok[0]} out of place {context}")
            else:
                raise BVHError(tok[1], f"unexpected {quoted(tok[0])} {context}")
            tok = take()

    first = take()
    if first is None:
        raise BVHError(motion_line, f"no ROOT joint before {end}")
    if first[0] != "ROOT":
        raise BVHError(first[1], f"expected ROOT, found {quoted(first[0])}")
    joint(-1, first[1], 1)
    extra = take()
    if extra is not None:
        if extra[0] == "}":
            raise BVHError(extra[1], "unbalanced braces: '}' without a matching '{'")
        if extra[0] == "ROOT":
            raise BVHError(extra[1], "more than one ROOT is not supported")
        raise BVHError(extra[1], f"unexpected {quoted(extra[0])} after the root joint")
    return Skeleton(names, parents, offsets, channels, end_sites)


def _parse_motion_header(lines: list[str], motion_index: int) -> tuple[float, int, int, int]:
    """fps, the 1-based lines of 'Frames:' and 'Frame Time:', and the declared frame count."""
    rest = lines[motion_index].split()[1:]
    if rest:
        raise BVHError(motion_index + 1, f"unexpected {quoted(rest[0])} after MOTION")
    i = motion_index + 1

    def next_line(what: str) -> int:
        nonlocal i
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise BVHError(max(i, 1), f"truncated file: missing '{what}' line")
        i += 1
        return i  # 1-based line number of the line just taken

    def header_value(label: str, pattern: str, kind: type, what: str) -> tuple[int, str, float]:
        """(line, the value as written, the value) of a 'Label: value' line."""
        line = next_line(label)
        m = re.fullmatch(pattern + r"\s*:\s*(\S*)\s*", lines[line - 1], re.IGNORECASE)
        if m is None:
            raise BVHError(line, f"expected '{label} {what}', found {quoted(lines[line - 1].strip())}")
        written = m.group(1)
        # plain ASCII numbers only: Python's int() and float() also take '1_0' and other scripts' digits
        if not (_WHOLE_NUMBER if kind is int else _DECIMAL_NUMBER).fullmatch(written):
            raise BVHError(line, f"{label} {quoted(written)} is not {what}")
        return line, written, kind(written)

    frames_line, _, declared = header_value("Frames:", r"\s*frames", int, "a whole number of frames")
    if declared < 0:
        raise BVHError(frames_line, f"negative frame count {declared}")
    time_line, written, frame_time = header_value("Frame Time:", r"\s*frame\s+time", float, "a number of seconds")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BVHError(time_line, f"frame time must be a positive number of seconds, got {written}")
    if frame_time < MIN_FRAME_TIME_S:
        raise BVHError(time_line, f"frame time {written} s is shorter than {MIN_FRAME_TIME_S:g} s (over 10,000 fps)")
    if frame_time > MAX_FRAME_TIME_S:
        raise BVHError(time_line, f"frame time {written} s is longer than {MAX_FRAME_TIME_S:g} s (under 0.1 fps)")
    return _fps_from_frame_time(frame_time, written), frames_line, time_line, declared


def _fps_from_frame_time(frame_time: float, written: str) -> float:
    """1/frame_time, snapped to a whole fps when the written frame time is that one's, rounded.

    '.0083333' is 1/120 cut to 7 decimals, so the clip is 120 fps, not 120.0005. A frame time
    with fewer than 3 significant digits ('0.007') is taken literally unless it is exact.
    """
    fps = 1.0 / frame_time
    whole = round(fps)
    if whole < 1:
        return fps
    if abs(whole * frame_time - 1.0) < 1e-12:
        return float(whole)
    mantissa = written.lstrip("+").lower()
    if "e" in mantissa or "." not in mantissa:
        return fps
    decimals = len(mantissa.split(".")[1])
    significant = len(mantissa.replace(".", "").lstrip("0"))
    if significant >= 3 and abs(round(1.0 / whole, decimals) - frame_time) <= 1e-12 * frame_time:
        return float(whole)
    return fps


_POW10 = 10.0 ** np.arange(23)


def _parse_frames(block: bytes, first_line: int, channel_count: int, declared: int, frames_line: int) -> np.ndarray:
    """(F, C) channel values from the frame lines, checked line by line without a per-value loop."""
    raw = np.frombuffer(block, dtype=np.uint8)
    padded = np.zeros(raw.size + 2, dtype=bool)  # a blank before and after, so every token opens and closes
    filled = np.greater(raw, 32, out=padded[1:-1])  # tab, LF, VT, FF, CR and space are <= 32 (other control bytes are caught below)
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    starts = edges[0::2]  # first byte of each token
    lengths = edges[1::2] - starts
    breaks = np.flatnonzero(raw == 10)
    if 13 in block:  # a lone CR ends a line too (CR LF is one break)
        lone_cr = raw == 13
        lone_cr[:-1] &= raw[1:] != 10
        breaks = np.flatnonzero((raw == 10) | lone_cr)
    per_line = np.diff(np.searchsorted(starts, breaks), prepend=0, append=starts.size)
    value_lines = np.flatnonzero(per_line)  # blank lines are skipped
    present = value_lines.size
    if declared == 0:
        raise BVHError(frames_line, "Frames: 0 - the file holds no motion")
    if channel_count == 0:
        raise BVHError(frames_line, "the hierarchy declares no channels, so there is no motion to read")
    wrong = value_lines[per_line[value_lines] != channel_count]
    if wrong.size:
        k = int(wrong[0])
        frame = int(np.searchsorted(value_lines, k))  # how many frame lines come before it
        if frame >= declared:  # (trailing text was "motion line has 6 values, expected 96")
            raise BVHError(first_line + k, f"text after the {declared} frames the file declares ({per_line[k]} values "
                                           f"where a frame has {channel_count}): remove it, or give the right Frames:")
        if frame == present - 1 and per_line[k] < channel_count:
            raise BVHError(first_line + k, f"the last frame is cut short: {per_line[k]} of its {channel_count} values")
        raise BVHError(first_line + k, f"motion line has {per_line[k]} values, expected {channel_count} (one per channel)")
    if present != declared:
        if abs(present - declared) == 1 and present > 0:
            warnings.warn(
                BVHWarning(frames_line, f"declares {declared} frames but {present} frame lines follow; reading {present}"),
                stacklevel=4,
            )
        else:
            raise BVHError(frames_line, f"declares {declared} frames but {present} frame lines follow")
    values = _decimals(raw, filled, starts, lengths)
    if values is None:  # exponents, long mantissas or bad tokens: the general conversion
        values = _general_numbers(block)
    if values is None or values.size != present * channel_count or not np.all(np.isfinite(values)):
        _raise_bad_number(block, first_line)
    values = values.reshape(present, channel_count)
    beyond = np.flatnonzero(np.abs(values).max(axis=1) > MAX_CHANNEL_VALUE)
    if beyond.size:  # (angles that large have lost every degree to rounding)
        row = int(beyond[0])
        value = values[row][np.abs(values[row]) > MAX_CHANNEL_VALUE][0]
        raise BVHError(first_line + int(value_lines[row]), f"motion value {value:g} is beyond ±{MAX_CHANNEL_VALUE:g} "
                                                          f"(no position in units nor angle in degrees is that large)")
    return values


def _decimals(raw: np.ndarray, filled: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray | None:
    """Values of plain decimal tokens ([-+]digits[.digits], at most 15 digits), or None if any other.

    Tokens are laid out as columns of a (width, tokens) byte matrix and read by Horner's
    rule one character position at a time. The integer mantissa is exact in float64, so
    one division by a power of ten gives the correctly rounded double, as strtod does.
    """
    if starts.size == 0:
        return None
    # Only digits, '.', '-', '+' and blanks: letters (exponents, nan) and control bytes go the general way.
    if np.any((raw > 57) | ((raw < 48) & filled & (raw != 46) & (raw != 45) & (raw != 43)) | ((raw < 32) & ((raw < 9) | (raw > 13)))):
        return None
    sign = (raw == 45) | (raw == 43)
    if np.any(sign[1:] & filled[:-1]):  # a sign inside a token
        return None
    width = int(lengths.max())
    if width > 17:
        return None
    padded = np.concatenate([raw, np.full(width, 32, dtype=np.uint8)])
    chars = padded[starts[None, :] + np.arange(width)[:, None]]
    inside = np.arange(width)[:, None] < lengths[None, :]
    digit_value = chars - np.uint8(48)  # wraps around for non-digits
    digit = (digit_value < 10) & inside
    dot = (chars == 46) & inside
    mantissa = np.zeros(starts.size)
    dots = np.zeros(starts.size, dtype=np.int8)
    fraction = np.zeros(starts.size, dtype=np.int8)
    for c in range(width):
        mantissa = np.where(digit[c], mantissa * 10.0 + digit_value[c], mantissa)
        dots += dot[c]
        fraction += digit[c] & (dots > 0)
    digit_count = lengths - sign[starts] - dots
    if dots.max() > 1 or digit_count.min() < 1 or digit_count.max() > 15:
        return None
    values = mantissa / _POW10[fraction]
    np.negative(values, out=values, where=raw[starts] == 45)
    return values


BAD_NUMBER_CHUNK_BYTES = 1 << 20  # the failing lines are looked for a megabyte at a time


def _raise_bad_number(block: bytes, first_line: int) -> None:
    """Only on failure: find the first line with a token that is not a finite number. Chunks of whole lines that
    convert at once are passed over; the first that does not is read token by token."""
    block = block.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    start, line_at = 0, first_line
    while start < len(block):
        end = block.find(b"\n", min(start + BAD_NUMBER_CHUNK_BYTES, len(block)))
        end = len(block) if end < 0 else end + 1
        chunk = block[start:end]
        if not _converts(chunk):
            for k, line in enumerate(chunk.decode("utf-8", errors="replace").split("\n")):
                for word in line.split():
                    if _DECIMAL_NUMBER.fullmatch(word):
                        continue
                    try:
                        finite = bool(np.isfinite(float(word)))
                    except ValueError:
                        finite = True
                    raise BVHError(line_at + k, f"not {'a' if finite else 'a finite'} number: {quoted(word)}")
        line_at += chunk.count(b"\n")
        start = end
    raise BVHError(first_line, "motion values could not be read as numbers")


def _general_numbers(block: bytes) -> np.ndarray | None:
    """Every number of `block` by numpy's general conversion, or None where it stops at a token it cannot read
    (it warns, not raises, on one: the values up to it would come back)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            return np.fromstring(block.decode("utf-8", errors="replace"), dtype=float, sep=" ")
    except (ValueError, DeprecationWarning):
        return None


def _converts(chunk: bytes) -> bool:
    """Every token of `chunk` a finite number, as the general conversion reads them."""
    values = _general_numbers(chunk)
    return values is not None and values.size == len(chunk.split()) and bool(np.all(np.isfinite(values)))


def _motion_from_channels(skeleton: Skeleton, fps: float, values: np.ndarray, scale: float) -> Motion:
    frames = values.shape[0]
    J = skeleton.joint_count
    by_order: dict[str, tuple[list[int], list[list[int]]]] = {}
    position_columns: list[tuple[int, int, int]] = []  # (joint, axis, column)
    column = 0
    general = []  # joints whose rotation channels are not three distinct axes
    for j, chans in enumerate(skeleton.channels):
        rot_cols, rot_axes = [], ""
        for c in chans:
            if c in POSITION_CHANNELS:
                position_columns.append((j, _AXIS[c[0]], column))
            else:
                rot_cols.append(column)
                rot_axes += c[0]
            column += 1
        if len(rot_axes) == 3:
            joints, cols = by_order.setdefault(rot_axes, ([], []))
            joints.append(j)
            cols.append(rot_cols)
        elif rot_axes:
            general.append((j, rot_axes, rot_cols))
    moving = any(j for j, _, _ in position_columns)  # non-root joints with position channels
    # Only the root's translation is per frame unless other joints have position channels too.
    translations = np.broadcast_to(skeleton.offsets if moving else skeleton.offsets[:1], (frames, J if moving else 1, 3)).copy()
    for j, axis, col in position_columns:
        if moving or j == 0:
            translations[:, j, axis] = values[:, col] * scale

    def radians(cols) -> np.ndarray:
        angles = values[:, np.array(cols)]
        return np.deg2rad(angles, out=angles)

    if len(by_order) == 1 and not general and len(next(iter(by_order.values()))[0]) == J:
        order, (_, cols) = next(iter(by_order.items()))  # every joint in one order: no scatter
        rotations = quat.from_euler(radians(cols), order)
    else:
        rotations = quat.identity((frames, J))
        for order, (joints, cols) in by_order.items():
            rotations[:, joints] = quat.from_euler(radians(cols), order)
    for j, axes, cols in general:
        for axis, col in zip(axes, cols):  # intrinsic: each later channel applies in the rotated frame
            unit = np.eye(3)[_AXIS[axis]]
            rotations[:, j] = quat.mul(rotations[:, j], quat.from_axis_angle(unit, np.deg2rad(values[:, col])))
    return Motion(skeleton, fps, translations[:, 0], rotations, translations if moving else None)


# ---------------------------------------------------------------------------- writing


# The root's position channels hold where it is: its OFFSET is written as zero, as CMU's files have it. Readers differ
# on a root with both (three.js adds them), and a walk's BVH stood 0.98 m up in those that add.
ROOT_OFFSET = np.zeros(3)


def write_bvh(motion: Motion, path: str | Path | None = None, *, order: str | None = None, precision: int = 6) -> str:
    """BVH text for `motion` (written to `path` too when given).

    `order` is the Euler order for every joint (e.g. 'ZXY'); None keeps each joint's own.
    `precision` is the number of decimals of every value. Joints whose translation moves
    (Motion.translations differs from the offset) get position channels.
    """
    if order is not None:
        order = order.upper()
        if order not in quat.EULER_ORDERS:
            raise ValueError(f"order must be one of {', '.join(quat.EULER_ORDERS)}, got {order!r}")
    if not (isinstance(precision, (int, np.integer)) and 0 <= precision <= 15):
        raise ValueError(f"precision must be a whole number of decimals in 0..15, got {precision!r}")
    sk = motion.skeleton
    J, F = sk.joint_count, motion.frame_count
    if F == 0:
        raise ValueError("cannot write a motion with no frames")
    for name in sk.names:
        if not name.strip() or name != name.strip() or any(c in name for c in "\r\n{}"):
            raise ValueError(f"joint name {quoted(name)} cannot be written to BVH (blank, padded, or holding a line break or brace)")
    local = motion.local_positions()
    finite = np.all(np.isfinite(local), axis=(1, 2)) & np.all(np.isfinite(motion.rotations), axis=(1, 2))
    if not finite.all():
        raise ValueError(f"frame {int(np.flatnonzero(~finite)[0])} holds a non-finite value; BVH cannot store it")
    has_position = [j == 0 or sk.has_position_channels(j) for j in range(J)]
    if motion.translations is not None:
        moves = np.any(np.abs(motion.translations - sk.offsets) > 0.5 * 10.0**-precision, axis=0).any(axis=-1)
        has_position = [h or bool(m) for h, m in zip(has_position, moves)]
    orders = [order or sk.rotation_order(j) for j in range(J)]

    children = [[] for _ in range(J)]
    for j in range(1, J):
        children[sk.parents[j]].append(j)
    # the hierarchy lists the joints depth first, and the MOTION columns must follow it: a skeleton whose joints
    # are not in that order (a toe joint added at the end) had its channels written in another
    written, stack = [], [0]
    while stack:
        written.append(j := stack.pop())
        stack.extend(reversed(children[j]))

    columns: list[np.ndarray] = []
    layouts: list[tuple[str, ...]] = [()] * J
    euler = np.empty((F, J, 3))
    for o in set(orders):
        joints = [j for j in range(J) if orders[j] == o]
        euler[:, joints] = np.rad2deg(quat.to_euler(motion.rotations[:, joints], o))
    for j in written:
        chans: tuple[str, ...] = ()
        if has_position[j]:
            chans = POSITION_CHANNELS
            columns.append(local[:, j])
        chans += tuple(f"{a}rotation" for a in orders[j])
        columns.append(euler[:, j])
        layouts[j] = chans
    values = np.concatenate(columns, axis=1)

    num = f"%.{precision}f"
    length = f"%.{max(precision, 6)}f"  # offsets keep at least micro-unit precision
    out = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        out.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {sk.names[j]}")
        out.append(pad + "{")
        out.append(f"{pad}\tOFFSET " + " ".join(length % x for x in (ROOT_OFFSET if j == 0 else sk.offsets[j])))
        out.append(f"{pad}\tCHANNELS {len(layouts[j])} " + " ".join(layouts[j]))
        for c in children[j]:
            emit(c, depth + 1)
        if j in sk.end_sites:
            out.append(f"{pad}\tEnd Site")
            out.append(pad + "\t{")
            out.append(f"{pad}\t\tOFFSET " + " ".join(length % x for x in sk.end_sites[j]))
            out.append(pad + "\t}")
        out.append(pad + "}")

    emit(0, 0)
    out.append("MOTION")
    out.append(f"Frames: {F}")
    out.append(f"Frame Time: {1.0 / motion.fps!r}")  # shortest text that reads back as the same double
    # One format operation over all values (no per-value Python loop).
    row = " ".join([num] * values.shape[1]) + "\n"
    body = (row * F) % tuple(values.ravel().tolist())
    text = "\n".join(out) + "\n" + body
    if path is not None:
        Path(path).write_text(text, newline="\n")
    return text
