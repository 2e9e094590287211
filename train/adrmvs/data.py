"""Reader of WHU-layout datasets as `adr-mvs synth` writes them (docs/formats.md, its dataset
part; docs/design-notes.md N7, N8). Pure Python + numpy: a small PNG decoder (zlib), PFM, the
WHU camera text and `pair.txt`.

- Images: RGB8 (or RGBA8) PNG -> float RGB in [0, 1].
- Cameras: camera->world `T_wc` with X right / Y up; converted once to OpenCV world->camera:
  `R_wc <- R_wc diag(1, -1, -1)`, `T_cw = inverse(T_wc)`, `K = [[f, 0, x0], [0, f, y0], [0, 0, 1]]`.
- GT depth: 16-bit gray PNG, metres = value / 64, 0 = invalid.
- Mono depth prior: PFM (bottom row first), relative inverse-depth-like; its per-image
  (min, max) is taken over the whole image before any crop, so every crop is scaled the same.
- Mono normal prior: 16-bit RGB PNG, n = 2 v / 65535 - 1 (camera-facing, OpenCV frame).

A sample is a reference view and its first N source views from `pair.txt` (or the sorted
nearest-first default). Crops (training) keep the principal point consistent
(cx -= x0, cy -= y0) and use even offsets so the half-resolution grid stays corner-aligned.
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass

import numpy as np
import torch

DEPTH_PNG_SCALE = 64.0


# ---------------------------------------------------------------------------------------------
# PNG


def _paeth_row(line: bytearray, prev: bytes, bpp: int) -> None:
    for i in range(len(line)):
        a = line[i - bpp] if i >= bpp else 0
        b = prev[i]
        c = prev[i - bpp] if i >= bpp else 0
        p = a + b - c
        pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
        pred = a if (pa <= pb and pa <= pc) else (b if pb <= pc else c)
        line[i] = (line[i] + pred) & 0xFF


def read_png(path: str) -> np.ndarray:
    """Decode a non-interlaced PNG (gray / RGB / RGBA, 8 or 16 bit) to an array
    `(H, W[, C])` of uint8 or uint16."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path}: not a PNG")
    pos, idat = 8, []
    width = height = depth = ctype = None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            width, height, depth, ctype, _, _, interlace = struct.unpack(">IIBBBBB", body)
            if interlace:
                raise ValueError(f"{path}: interlaced PNG not supported")
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    chans = {0: 1, 2: 3, 6: 4, 4: 2}.get(ctype)
    if chans is None or depth not in (8, 16):
        raise ValueError(f"{path}: colour type {ctype} / bit depth {depth} not supported")
    bpp = chans * depth // 8
    stride = width * bpp
    raw = zlib.decompress(b"".join(idat))
    out = np.empty((height, stride), dtype=np.uint8)
    prev = bytes(stride)
    for y in range(height):
        ft = raw[y * (stride + 1)]
        line = bytearray(raw[y * (stride + 1) + 1 : (y + 1) * (stride + 1)])
        if ft == 0:
            pass
        elif ft == 1:
            arr = np.frombuffer(bytes(line), np.uint8).reshape(width, bpp).astype(np.int64)
            line = bytearray((np.cumsum(arr, axis=0) & 0xFF).astype(np.uint8).tobytes())
        elif ft == 2:
            arr = (np.frombuffer(bytes(line), np.uint8).astype(np.int64)
                   + np.frombuffer(prev, np.uint8)) & 0xFF
            line = bytearray(arr.astype(np.uint8).tobytes())
        elif ft == 3:
            for i in range(stride):
                a = line[i - bpp] if i >= bpp else 0
                line[i] = (line[i] + ((a + prev[i]) >> 1)) & 0xFF
        elif ft == 4:
            _paeth_row(line, prev, bpp)
        else:
            raise ValueError(f"{path}: bad filter type {ft}")
        out[y] = np.frombuffer(bytes(line), np.uint8)
        prev = bytes(line)
    if depth == 16:
        arr = out.reshape(height, width * chans, 2).astype(np.uint16)
        arr = (arr[..., 0] << 8) | arr[..., 1]
    else:
        arr = out
    arr = arr.reshape(height, width, chans)
    return arr[..., 0] if chans == 1 else arr


def read_pfm(path: str) -> np.ndarray:
    """One-channel PFM (`Pf`), bottom row first on disk; returns top row first, float32."""
    with open(path, "rb") as f:
        header = f.readline().strip()
        if header != b"Pf":
            raise ValueError(f"{path}: expected a one-channel PFM")
        dims = f.readline().split()
        while len(dims) < 2:
            dims += f.readline().split()
        w, h = int(dims[0]), int(dims[1])
        scale = float(f.readline().strip())
        dt = "<f4" if scale < 0 else ">f4"
        arr = np.frombuffer(f.read(w * h * 4), dtype=dt).reshape(h, w)
    return np.flipud(arr).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# Cameras and pairs


@dataclass
class Camera:
    k: np.ndarray  # (3, 3) float64
    t_cw: np.ndarray  # (4, 4) float64 world->camera, OpenCV
    d_min: float
    d_max: float
    interval: float


def read_whu_camera(path: str) -> Camera:
    words = open(path).read().split()
    if not words or words[0] != "extrinsic":
        raise ValueError(f"{path}: expected 'extrinsic'")
    nums = [float(w) for w in words[1:23]]
    t_wc = np.array(nums[:16], dtype=np.float64).reshape(4, 4)
    f, x0, y0, d_min, d_max, interval = nums[16:22]
    t_wc[:3, :3] = t_wc[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    t_cw = np.linalg.inv(t_wc)
    k = np.array([[f, 0.0, x0], [0.0, f, y0], [0.0, 0.0, 1.0]])
    return Camera(k, t_cw, d_min, d_max, interval)


def read_pair_file(path: str) -> list[tuple[int, list[int]]]:
    nums = [int(w) for w in open(path).read().split()]
    n, pos, out = nums[0], 1, []
    for _ in range(n):
        ref, cnt = nums[pos], nums[pos + 1]
        out.append((ref, nums[pos + 2 : pos + 2 + cnt]))
        pos += 2 + cnt
    return out


def default_pairs(views: list[int]) -> list[tuple[int, list[int]]]:
    return [(r, sorted((v for v in views if v != r), key=lambda v: (abs(v - r), v)))
            for r in views]


# ---------------------------------------------------------------------------------------------
# Dataset


def _project_crop_centre(ref: Camera, src: Camera, origin, size, depth: float):
    """Source pixel `(u, v)` of the reference crop's centre at `depth`, or None if behind."""
    (y0, x0), (ch, cw) = origin, size
    centre = np.array([x0 + 0.5 * cw - 0.5, y0 + 0.5 * ch - 0.5, 1.0])
    p_ref = depth * (np.linalg.inv(ref.k) @ centre)
    world = np.linalg.inv(ref.t_cw) @ np.append(p_ref, 1.0)
    p_src = (src.t_cw @ world)[:3]
    if p_src[2] <= 0:
        return None
    u, v = (src.k @ p_src)[:2] / p_src[2]
    return float(u), float(v)


def projects_inside(ref: Camera, src: Camera, origin, size, image, depth: float) -> bool:
    """Whether the reference crop's centre at `depth` lands inside the source image."""
    uv = _project_crop_centre(ref, src, origin, size, depth)
    return uv is not None and 0 <= uv[0] < image[1] and 0 <= uv[1] < image[0]


def source_crop_origin(ref: Camera, src: Camera, origin, size, image, depth: float):
    """Top-left `(y, x)` (even, inside the image) of the `size` crop of a source view whose
    centre is where the centre of the reference crop at `origin` projects at `depth` (metres,
    camera z). Both cameras are uncropped."""
    (y0, x0), (ch, cw), (h, w) = origin, size, image
    uv = _project_crop_centre(ref, src, origin, size, depth)
    if uv is None:
        return (y0, x0)
    u, v = uv
    ox = int(np.clip(2 * round((u + 0.5 - 0.5 * cw) / 2), 0, w - cw))
    oy = int(np.clip(2 * round((v + 0.5 - 0.5 * ch) / 2), 0, h - ch))
    return (oy - oy % 2, ox - ox % 2)


class WhuDataset(torch.utils.data.Dataset):
    """Samples of a WHU-layout root. `crop=(h, w)`: random (or, with `train=False`, centred)
    crops; `h`, `w` must be divisible by 16 for the network."""

    def __init__(self, root: str, n_views: int = 3, crop=None, train: bool = True, seed=0):
        self.root = root
        self.n_views = n_views
        self.crop = crop
        self.train = train
        self.rng = np.random.default_rng(seed)
        idx = os.path.join(root, "index.txt")
        images = os.path.join(root, "Images")
        if os.path.isfile(idx):
            sets = [s for s in open(idx).read().split() if s]
        else:
            sets = sorted(d for d in os.listdir(images) if os.path.isdir(os.path.join(images, d)))
        pair_path = os.path.join(root, "pair.txt")
        global_pairs = read_pair_file(pair_path) if os.path.isfile(pair_path) else None
        self.samples = []
        for s in sets:
            sdir = os.path.join(images, s)
            pairs = global_pairs or default_pairs(
                sorted(int(v) for v in os.listdir(sdir) if v.isdigit()))
            for ref, srcs in pairs:
                if len(srcs) + 1 < n_views:
                    raise ValueError(f"{s}: view {ref} has too few sources")
                names = sorted(f[:-4] for f in os.listdir(os.path.join(sdir, str(ref)))
                               if f.endswith(".png"))
                for name in names:
                    self.samples.append((s, [ref] + srcs[: n_views - 1], name))
        self._cache: dict = {}

    def __len__(self):
        return len(self.samples)

    def _path(self, folder, s, v, name, ext):
        return os.path.join(self.root, folder, s, str(v), f"{name}.{ext}")

    def _view(self, s, v, name, need_priors: bool):
        key = (s, v, name, need_priors)
        if key in self._cache:
            return self._cache[key]
        img = read_png(self._path("Images", s, v, name, "png"))[..., :3].astype(np.float32) / 255
        cam = read_whu_camera(self._path("Cams", s, v, name, "txt"))
        rec = {"image": img, "cam": cam}
        if need_priors:
            dp = self._path("Depths", s, v, name, "png")
            rec["depth"] = (read_png(dp).astype(np.float32) / DEPTH_PNG_SCALE
                            if os.path.isfile(dp) else None)
            mono = read_pfm(self._path("MonoDepths", s, v, name, "pfm"))
            rec["mono"] = mono
            rec["mono_range"] = (float(mono.min()), float(mono.max()))
            nrm = read_png(self._path("MonoNormals", s, v, name, "png")).astype(np.float32)
            rec["normal"] = nrm / 65535.0 * 2.0 - 1.0
        self._cache[key] = rec
        return rec

    def __getitem__(self, i):
        s, views, name = self.samples[i]
        recs = [self._view(s, v, name, j == 0) for j, v in enumerate(views)]
        h, w = recs[0]["image"].shape[:2]
        if self.crop:
            ch, cw = self.crop
            if self.train:
                # A few draws, keeping the first crop every source sees (its centre projects
                # inside every source image); crops no source sees teach the matcher nothing.
                cam0 = recs[0]["cam"]
                mid = 0.5 * (cam0.d_min + cam0.d_max)
                for _ in range(8):
                    y0 = 2 * int(self.rng.integers(0, (h - ch) // 2 + 1))
                    x0 = 2 * int(self.rng.integers(0, (w - cw) // 2 + 1))
                    if all(projects_inside(cam0, r["cam"], (y0, x0), (ch, cw), (h, w), mid)
                           for r in recs[1:]):
                        break
            else:
                y0, x0 = 2 * ((h - ch) // 4), 2 * ((w - cw) // 4)
        else:
            ch, cw, y0, x0 = h, w, 0, 0
        sl = (slice(y0, y0 + ch), slice(x0, x0 + cw))
        ref, cam = recs[0], recs[0]["cam"]
        # Each source is cut where the reference crop looks in it (its centre projected at the
        # middle of the depth range), not at the reference's offset: the views are tens of
        # metres apart, so the same offset would show another patch of ground.
        mid = 0.5 * (cam.d_min + cam.d_max)
        offsets = [(y0, x0)] + [source_crop_origin(cam, r["cam"], (y0, x0), (ch, cw), (h, w), mid)
                                for r in recs[1:]]
        ks, ts, crops = [], [], []
        for r, (oy, ox) in zip(recs, offsets):
            k = r["cam"].k.copy()
            k[0, 2] -= ox
            k[1, 2] -= oy
            ks.append(k)
            ts.append(r["cam"].t_cw)
            crops.append(r["image"][oy:oy + ch, ox:ox + cw])
        depth = ref["depth"][sl] if ref["depth"] is not None else np.zeros((ch, cw), np.float32)
        return {
            "images": torch.from_numpy(np.stack(crops)
                                       .transpose(0, 3, 1, 2).copy()),
            "intrinsics": torch.from_numpy(np.stack(ks)).float(),
            "extrinsics": torch.from_numpy(np.stack(ts)),  # float64
            "d_min": torch.tensor(cam.d_min, dtype=torch.float32),
            "d_max": torch.tensor(cam.d_max, dtype=torch.float32),
            "interval": torch.tensor(cam.interval, dtype=torch.float32),
            "mono_depth": torch.from_numpy(ref["mono"][sl].copy()),
            "mono_range": torch.tensor(ref["mono_range"], dtype=torch.float32),
            "mono_normal": torch.from_numpy(ref["normal"][sl].transpose(2, 0, 1).copy()),
            "depth_gt": torch.from_numpy(depth.copy()),
        }
