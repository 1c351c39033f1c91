"""Debian's chromium, headless, driven from the command line: dump a page's DOM, take a screenshot, read PNGs.

No driver package: `--dump-dom` prints the DOM after the page's scripts ran (within --virtual-time-budget),
`--screenshot` writes a PNG, decoded here with zlib. WebGL runs on SwiftShader (software), so the viewer
really draws on a machine without a GPU.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import zlib
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-sync",
    "--disable-background-networking", "--disable-component-update", "--hide-scrollbars",
    "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
]


def chromium_or_skip() -> str:
    """The chromium binary; absent: the test skips, or fails where CI is set (CI installs it)."""
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    reason = "chromium is not installed (the README set-up and .ci/run install Debian's chromium)"
    if os.environ.get("CI"):
        pytest.fail(reason)
    pytest.skip(reason)


def run(binary: str, profile: Path, *args: str, timeout: float = 90) -> str:
    result = subprocess.run(
        [binary, *FLAGS, f"--user-data-dir={profile}", *args],
        capture_output=True, text=True, timeout=timeout,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def dump_dom(binary: str, profile: Path, url: str, budget_ms: int = 8000) -> str:
    return run(binary, profile, f"--virtual-time-budget={budget_ms}", "--dump-dom", url)


def screenshot(binary: str, profile: Path, url: str, path: Path, size: tuple[int, int] = (800, 600)) -> np.ndarray:
    window = f"--window-size={size[0]},{size[1]}"
    run(binary, profile, "--virtual-time-budget=8000", window, f"--screenshot={path}", url)
    return read_png(path.read_bytes())


class _Attributes(HTMLParser):
    def __init__(self, element_id: str):
        super().__init__()
        self.element_id = element_id
        self.found: dict[str, str] | None = None
        self.text = ""
        self._inside = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = {k: v or "" for k, v in attrs}
        if values.get("id") == self.element_id:
            self.found = values
            self._inside = True

    def handle_endtag(self, tag: str) -> None:
        self._inside = False

    def handle_data(self, data: str) -> None:
        if self._inside:
            self.text += data


def element(dom: str, element_id: str) -> tuple[dict[str, str], str] | None:
    """The attributes and text of the element with this id in a dumped DOM, or None."""
    parser = _Attributes(element_id)
    parser.feed(dom)
    return None if parser.found is None else (parser.found, parser.text)


def read_png(data: bytes) -> np.ndarray:
    """An 8-bit RGB or RGBA, non-interlaced PNG as an (height, width, channels) uint8 array."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    pos, idat, header = 8, b"", b""
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            header = body
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    width, height, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", header)
    assert depth == 8 and colour in (2, 6) and interlace == 0, (depth, colour, interlace)
    channels = 3 if colour == 2 else 4
    raw = zlib.decompress(idat)
    stride = width * channels
    out = np.zeros((height, stride), dtype=np.uint8)
    previous = np.zeros(stride, dtype=np.int64)
    for row in range(height):
        start = row * (stride + 1)
        kind = raw[start]
        line = np.frombuffer(raw, dtype=np.uint8, count=stride, offset=start + 1).astype(np.int64)
        if kind == 0:
            current = line
        elif kind == 2:  # up
            current = (line + previous) % 256
        else:  # sub, average, paeth: each byte depends on the one a pixel to its left
            current = np.zeros(stride, dtype=np.int64)
            values, above = line.tolist(), previous.tolist()
            decoded = [0] * stride
            for i in range(stride):
                left = decoded[i - channels] if i >= channels else 0
                up = above[i]
                corner = above[i - channels] if i >= channels else 0
                if kind == 1:
                    predictor = left
                elif kind == 3:
                    predictor = (left + up) // 2
                else:
                    p = left + up - corner
                    pa, pb, pc = abs(p - left), abs(p - up), abs(p - corner)
                    predictor = left if pa <= pb and pa <= pc else (up if pb <= pc else corner)
                decoded[i] = (values[i] + predictor) % 256
            current = np.array(decoded, dtype=np.int64)
        out[row] = current
        previous = current
    return out.reshape(height, width, channels)
