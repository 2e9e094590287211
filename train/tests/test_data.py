"""WHU reader: PNG decoding (all five filters, 8/16 bit), PFM row order, camera conversion."""

import struct
import zlib

import numpy as np

from adrmvs import data
from adrmvs.data import read_pfm, read_png, read_whu_camera


def _chunk(kind, body):
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def _paeth(a, b, c):
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    return a if pa <= pb and pa <= pc else (b if pb <= pc else c)


def write_png(path, arr, depth):
    """Independent encoder: row y uses filter y % 5."""
    h, w = arr.shape[:2]
    chans = 1 if arr.ndim == 2 else arr.shape[2]
    ctype = {1: 0, 3: 2, 4: 6}[chans]
    if depth == 16:
        rows = [arr[y].astype(">u2").tobytes() for y in range(h)]
    else:
        rows = [arr[y].astype(np.uint8).tobytes() for y in range(h)]
    bpp = chans * depth // 8
    raw = b""
    prev = bytes(len(rows[0]))
    for y, row in enumerate(rows):
        ft = y % 5
        out = bytearray()
        for i, x in enumerate(row):
            a = row[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            pred = [0, a, b, (a + b) // 2, _paeth(a, b, c)][ft]
            out.append((x - pred) & 0xFF)
        raw += bytes([ft]) + bytes(out)
        prev = row
    ihdr = struct.pack(">IIBBBBB", w, h, depth, ctype, 0, 0, 0)
    data = b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", zlib.compress(raw)) + _chunk(b"IEND", b"")
    open(path, "wb").write(data)


def test_png_all_filters_8_and_16_bit(tmp_path):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (11, 7, 3))
    write_png(tmp_path / "a.png", rgb, 8)
    assert (read_png(str(tmp_path / "a.png")) == rgb).all()
    gray16 = rng.integers(0, 65536, (10, 9))
    write_png(tmp_path / "b.png", gray16, 16)
    assert (read_png(str(tmp_path / "b.png")) == gray16).all()
    rgb16 = rng.integers(0, 65536, (6, 5, 3))
    write_png(tmp_path / "c.png", rgb16, 16)
    assert (read_png(str(tmp_path / "c.png")) == rgb16).all()


def test_pfm_is_bottom_row_first(tmp_path):
    arr = np.arange(6, dtype="<f4").reshape(2, 3)
    (tmp_path / "d.pfm").write_bytes(b"Pf\n3 2\n-1\n" + np.flipud(arr).tobytes())
    assert (read_pfm(str(tmp_path / "d.pfm")) == arr).all()


def test_whu_camera_conversion(tmp_path):
    # nadir camera at (10, 20, 550), WHU axes = world axes (R_wc = I)
    text = ("extrinsic\n1 0 0 10\n0 1 0 20\n0 0 1 550\n0 0 0 1\n\n5500 383.5 191.5\n\n"
            "480 580 0.1\n\n0 0 0 0 0 768 384\n")
    p = tmp_path / "c.txt"
    p.write_text(text)
    cam = read_whu_camera(str(p))
    assert np.allclose(cam.t_cw[:3, :3], np.diag([1.0, -1.0, -1.0]))
    # a ground point 550 m below the camera centre is at depth 550 on the optical axis
    x_c = cam.t_cw @ np.array([10.0, 20.0, 0.0, 1.0])
    assert np.allclose(x_c[:3], [0, 0, 550])
    # east of the camera is image right, north is image up (smaller row)
    assert (cam.t_cw @ np.array([11.0, 20, 0, 1]))[0] > 0
    assert (cam.t_cw @ np.array([10.0, 21, 0, 1]))[1] < 0
    assert cam.k[0, 0] == 5500 and cam.k[0, 2] == 383.5 and cam.k[1, 2] == 191.5
    assert (cam.d_min, cam.d_max, cam.interval) == (480, 580, 0.1)


def _nadir_camera(x: float, altitude: float = 550.0) -> "data.Camera":
    k = np.array([[800.0, 0, 383.5], [0, 800.0, 191.5], [0, 0, 1.0]])
    t = np.eye(4)
    t[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looks down, world z up
    t[:3, 3] = -(t[:3, :3] @ np.array([x, 0.0, altitude]))
    return data.Camera(k, t, altitude - 30.0, altitude + 30.0, 0.1)


def test_source_crop_follows_the_reference_crop():
    # Sources 60 m and 120 m along x: the ground under the reference crop's centre moves by
    # 800 * 60 / 550 = 87.3 px per source in x, and not at all in y.
    ref = _nadir_camera(0.0)
    for i, dx in enumerate((60.0, 120.0), start=1):
        src = _nadir_camera(dx)
        y, x = data.source_crop_origin(ref, src, (64, 300), (128, 256), (384, 768), 550.0)
        assert y == 64
        assert abs(x - (300 - 800 * dx / 550.0)) <= 2.0, (i, x)
        assert x % 2 == 0 and y % 2 == 0
        assert data.projects_inside(ref, src, (64, 300), (128, 256), (384, 768), 550.0)
    # a crop whose ground the source never sees is clamped to the image and reported outside
    far = _nadir_camera(400.0)
    y, x = data.source_crop_origin(ref, far, (64, 0), (128, 256), (384, 768), 550.0)
    assert (y, x) == (64, 0)
    assert not data.projects_inside(ref, far, (64, 0), (128, 256), (384, 768), 550.0)
