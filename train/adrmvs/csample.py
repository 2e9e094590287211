"""A compiled CPU sampler for the NCA gather (`csrc/nca_sample.c`), with its own backward.

Why: `torch.profiler` of an edge training step (64 x 128 crop, 1 thread) put PyTorch's 3-D
`grid_sample` at 58 % of the step, its backward alone at 40 %. The general sampler redoes
each sample's spatial cell for every depth candidate and channel; an NCA layer's samples
share their spatial position across both, so the C code computes each cell once (and each
sample's depth cell once for all channels).

The values are those of `ops.grid_sample_3d_threaded` on the same points (trilinear, zeros
padding), up to float rounding: this code takes the voxel coordinates directly instead of
going through `grid_sample`'s normalised ones. `tests/test_csample.py` checks the outputs
and every gradient against `grid_sample` in float64. Where a position lies exactly on a pixel
(every neighbour of a layer whose offsets are still zero) the sample has a kink and the
derivative depends on the side: this code always takes the cell to the right and below
(`floor`), while `grid_sample`'s rounding through normalised coordinates lands on either
side. Values are continuous there and agree; the offset gradients at such points differ.

The C file is compiled on first use with the system C compiler (`$CC`, else `cc`) into
`$ADRMVS_CACHE` (default `~/.cache/adrmvs`), keyed by a hash of the source and the flags, and
loaded through `ctypes` (no build tools beyond a C compiler). Work is spread over
`torch.get_num_threads()` threads; `ctypes` releases the GIL during each call. Where no
compiler is found, the tensors are not float32 CPU tensors, or `ADRMVS_NCA_SAMPLER=torch` is
set, `available()` is false and the twin takes `grid_sample`.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch

_SOURCE = Path(__file__).with_name("csrc") / "nca_sample.c"
# -march=native: the library is built on the machine that runs it; the plain flags are the
# fallback for a compiler that does not know the option. -ffp-contract=off: no fused
# multiply-adds the source does not write, so the rounding is the source's on every machine
# and does not move with the compiler's inlining (with fusion on, a whole training step's
# offset gradients drifted from grid_sample's by 1.1e-3 relative L2 instead of 3.4e-4).
_FLAG_SETS = (["-O3", "-march=native", "-ffp-contract=off"], ["-O3", "-ffp-contract=off"],
              ["-O3"])

_lib = None
_load_error: str | None = None
_pool: ThreadPoolExecutor | None = None


def _build() -> ctypes.CDLL:
    src = _SOURCE.read_bytes()
    cache = Path(os.environ.get("ADRMVS_CACHE", Path.home() / ".cache" / "adrmvs"))
    cache.mkdir(parents=True, exist_ok=True)
    cc = os.environ.get("CC", "cc")
    errors = []
    for flags in _FLAG_SETS:
        key = hashlib.sha256(src + " ".join([cc, *flags]).encode()).hexdigest()[:16]
        lib_path = cache / f"nca_sample-{key}.so"
        if not lib_path.exists():
            # Build beside the target and rename, so concurrent processes never load a
            # half-written library.
            fd, tmp = tempfile.mkstemp(suffix=".so", dir=cache)
            os.close(fd)
            cmd = [cc, *flags, "-shared", "-fPIC", "-o", tmp, str(_SOURCE), "-lm"]
            done = subprocess.run(cmd, capture_output=True, text=True)
            if done.returncode != 0:
                os.unlink(tmp)
                errors.append(f"{' '.join(cmd)}: {done.stderr.strip()}")
                continue
            os.replace(tmp, lib_path)
        return ctypes.CDLL(str(lib_path))
    raise OSError("; ".join(errors))


def _load():
    global _lib, _load_error
    if _lib is not None or _load_error is not None:
        return _lib
    try:
        lib = _build()
    except (OSError, subprocess.SubprocessError) as e:
        _load_error = str(e)
        return None
    p, i = ctypes.c_void_p, ctypes.c_int64
    for f in (lib.nca_cell_bytes, lib.nca_depth_cell_bytes):
        f.restype = i
        f.argtypes = []
    lib.nca_cells.restype = None
    lib.nca_cells.argtypes = [p, p, p, i, i, i]
    lib.nca_depth_cells.restype = None
    lib.nca_depth_cells.argtypes = [p, p, i, i, i, i]
    lib.nca_sample_forward.restype = None
    lib.nca_sample_forward.argtypes = [p, p, p, p, i, i, i, i, i]
    lib.nca_sample_backward.restype = None
    lib.nca_sample_backward.argtypes = [p] * 8 + [i] * 7
    _lib = lib
    return _lib


def available() -> bool:
    """Whether the compiled sampler can be used (built and loaded, not switched off)."""
    if os.environ.get("ADRMVS_NCA_SAMPLER", "") == "torch":
        return False
    return _load() is not None


def load_error() -> str | None:
    """Why the library could not be built, if it could not."""
    _load()
    return _load_error


def usable_for(vol: torch.Tensor) -> bool:
    """Whether `sample` takes `vol`: float32 on the CPU, planes indexable in 32 bits."""
    return (vol.device.type == "cpu" and vol.dtype == torch.float32
            and vol.shape[-1] * vol.shape[-2] < 2**31 and available())


def _ptr(t: torch.Tensor) -> ctypes.c_void_p:
    return ctypes.c_void_p(t.data_ptr())


def _run_all(calls) -> None:
    """Runs the `(function, args)` calls, concurrently when there are several."""
    global _pool
    if len(calls) == 1:
        f, args = calls[0]
        f(*args)
        return
    if _pool is None:
        _pool = ThreadPoolExecutor(max(2, os.cpu_count() or 2))
    for job in [_pool.submit(f, *args) for f, args in calls]:
        job.result()


def _split(n: int, parts: int) -> list[tuple[int, int]]:
    parts = max(1, min(parts, n))
    step = -(-n // parts)
    return [(a, min(n, a + step)) for a in range(0, n, step)]


def _cells(lib, px: torch.Tensor, py: torch.Tensor, h: int, w: int) -> torch.Tensor:
    m = px.numel()
    cells = torch.empty(m * lib.nca_cell_bytes(), dtype=torch.uint8)
    lib.nca_cells(_ptr(px), _ptr(py), _ptr(cells), h, w, m)
    return cells


def _depth_cells(lib, tau: torch.Tensor, threads: int) -> torch.Tensor:
    """The depth cells of one item's `tau` `(D, M)`, split over candidates."""
    d, m = tau.shape
    dcells = torch.empty(d * m * lib.nca_depth_cell_bytes(), dtype=torch.uint8)
    _run_all([(lib.nca_depth_cells, (_ptr(tau), _ptr(dcells), l0, l1, d, m))
              for l0, l1 in _split(d, threads)])
    return dcells


class _NcaSample(torch.autograd.Function):
    @staticmethod
    def forward(ctx, vol, px, py, tau):
        lib = _load()
        vol, px, py, tau = (t.contiguous() for t in (vol, px, py, tau))
        b, c, d, h, w = vol.shape
        m = px.shape[1]
        out = torch.empty((b, c, d, m), dtype=vol.dtype)
        threads = torch.get_num_threads()
        for i in range(b):
            cells = _cells(lib, px[i], py[i], h, w)
            dcells = _depth_cells(lib, tau[i], threads)
            _run_all([(lib.nca_sample_forward,
                       (_ptr(vol[i]), _ptr(cells), _ptr(dcells), _ptr(out[i]), u0, u1, d, h * w,
                        m))
                      for u0, u1 in _split(c * d, threads)])
        ctx.save_for_backward(vol, px, py, tau)
        return out

    @staticmethod
    def backward(ctx, gout):
        lib = _load()
        vol, px, py, tau = ctx.saved_tensors
        gout = gout.contiguous()
        b, c, d, h, w = vol.shape
        m = px.shape[1]
        threads = torch.get_num_threads()
        gvol = torch.zeros_like(vol)
        gpx, gpy, gtau = torch.zeros_like(px), torch.zeros_like(py), torch.zeros_like(tau)
        for i in range(b):
            cells = _cells(lib, px[i], py[i], h, w)
            dcells = _depth_cells(lib, tau[i], threads)
            # Split by channel where there are enough (disjoint parts of gvol), else by
            # candidate, where neighbouring candidates can write the same voxels: each part
            # then gets its own gvol. gpx, gpy and gtau are per part either way.
            if c >= threads:
                parts = [((c0, c1), (0, d)) for c0, c1 in _split(c, threads)]
            else:
                parts = [((0, c), (l0, l1)) for l0, l1 in _split(d, threads)]
            own_vol = len(parts) > 1 and c < threads
            bufs = [(torch.zeros_like(vol[i]) if own_vol else gvol[i], torch.zeros(m),
                     torch.zeros(m), torch.zeros(d, m)) for _ in parts]
            _run_all([(lib.nca_sample_backward,
                       (_ptr(vol[i]), _ptr(cells), _ptr(dcells), _ptr(gout[i]), _ptr(gv),
                        _ptr(gx), _ptr(gy), _ptr(gt), c0, c1, l0, l1, d, h * w, m))
                      for ((c0, c1), (l0, l1)), (gv, gx, gy, gt) in zip(parts, bufs)])
            if own_vol:
                gvol[i] = sum(buf[0] for buf in bufs)
            gpx[i] = sum(buf[1] for buf in bufs)
            gpy[i] = sum(buf[2] for buf in bufs)
            gtau[i] = sum(buf[3] for buf in bufs)
        return gvol, gpx, gpy, gtau


def sample(vol: torch.Tensor, px: torch.Tensor, py: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """Trilinear samples of `vol` `(B, C, D, H, W)`, zeros padding, in voxel coordinates:
    spatial positions `px`, `py` `(B, M)` shared by every channel and candidate, depth
    coordinates `tau` `(B, D, M)`. Returns `(B, C, D, M)`, differentiable in all four inputs.
    Only where `usable_for(vol)`."""
    return _NcaSample.apply(vol, px, py, tau)
