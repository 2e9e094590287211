//! Instruction-set variants of the hot loops and the choice between them.
//!
//! Every fast path exists as portable Rust (built for any target, the bare-metal default) and,
//! where it pays, as an explicit-SIMD variant isolated per instruction set (`x86` for AVX2 +
//! FMA, `neon` for aarch64). The scalar reference of each operator stays in its own module and is the oracle the
//! variants are tested against (`kernel/tests/simd_variants.rs`).
//!
//! Choice: [`Isa::best`] picks once per process. With the `std` feature (the host tools) it
//! asks the CPU at run time (AVX2 and FMA, else the portable path) and honours
//! [`ISA_ENV`] (`ADR_MVS_ISA=scalar|portable|avx2|neon`); without it (bare metal) it takes
//! what the target was compiled for (`-C target-feature=+avx2,+fma`, or the portable path).
//! On aarch64 NEON is part of the architecture and always taken. Callers that want a given variant (tests, benchmarks) pass an [`Isa`]; an
//! unavailable one is refused with a typed error, never run.

#[cfg(target_arch = "aarch64")]
mod neon;
#[cfg(target_arch = "x86_64")]
mod x86;

use crate::error::{Error, Result, ShapeError};
use core::sync::atomic::{AtomicU8, Ordering};

/// One instruction-set variant of the fast paths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Isa {
    /// The scalar reference implementation (the oracle; always available).
    Scalar,
    /// The restructured fast path in portable Rust (always available; what LLVM
    /// auto-vectorises for the target's baseline).
    Portable,
    /// The fast path with explicit AVX2 + FMA (x86-64 CPUs that have both).
    Avx2Fma,
    /// The fast path with explicit NEON (aarch64, where NEON is always present).
    Neon,
}

impl Isa {
    /// Every variant, the reference first.
    pub const ALL: [Isa; 4] = [Isa::Scalar, Isa::Portable, Isa::Avx2Fma, Isa::Neon];

    /// The variant's name, as benchmarks and `--profile` print it.
    pub const fn name(self) -> &'static str {
        match self {
            Isa::Scalar => "scalar",
            Isa::Portable => "portable",
            Isa::Avx2Fma => "avx2+fma",
            Isa::Neon => "neon",
        }
    }

    /// Whether this machine can run the variant.
    pub fn is_available(self) -> bool {
        match self {
            Isa::Scalar | Isa::Portable => true,
            Isa::Avx2Fma => avx2_fma_available(),
            Isa::Neon => cfg!(all(target_arch = "aarch64", target_feature = "neon")),
        }
    }

    /// The variants this machine can run, the reference first.
    pub fn available() -> impl Iterator<Item = Isa> {
        Isa::ALL.into_iter().filter(|isa| isa.is_available())
    }

    /// The fastest available variant, decided once and cached.
    pub fn best() -> Isa {
        match BEST.load(Ordering::Relaxed) {
            1 => Isa::Portable,
            2 => Isa::Avx2Fma,
            3 => Isa::Scalar,
            4 => Isa::Neon,
            _ => {
                let best = match requested() {
                    Some(isa) if isa.is_available() => isa,
                    _ if Isa::Avx2Fma.is_available() => Isa::Avx2Fma,
                    _ if Isa::Neon.is_available() => Isa::Neon,
                    _ => Isa::Portable,
                };
                BEST.store(best.code(), Ordering::Relaxed);
                best
            }
        }
    }

    /// The variant called `name` ([`Isa::name`], or `avx2`).
    pub fn from_name(name: &str) -> Option<Isa> {
        match name {
            "scalar" => Some(Isa::Scalar),
            "portable" => Some(Isa::Portable),
            "avx2+fma" | "avx2" => Some(Isa::Avx2Fma),
            "neon" => Some(Isa::Neon),
            _ => None,
        }
    }

    /// `Ok(self)` if available, else `Unsupported` (so an unavailable variant is never run).
    pub(crate) fn checked(self) -> Result<Isa> {
        if self.is_available() {
            Ok(self)
        } else {
            Err(Error::Shape(ShapeError::Unsupported {
                what: "instruction set not available on this CPU",
                got: self.code() as usize,
            }))
        }
    }

    const fn code(self) -> u8 {
        match self {
            Isa::Scalar => 3,
            Isa::Portable => 1,
            Isa::Avx2Fma => 2,
            Isa::Neon => 4,
        }
    }
}

/// [`Isa::best`]'s cache: 0 until decided, then [`Isa::code`].
static BEST: AtomicU8 = AtomicU8::new(0);

/// The environment variable that makes [`Isa::best`] take a given variant (if this CPU has
/// it), e.g. `ADR_MVS_ISA=scalar` to run the whole network on the reference loops.
pub const ISA_ENV: &str = "ADR_MVS_ISA";

#[cfg(feature = "std")]
fn requested() -> Option<Isa> {
    std::env::var(ISA_ENV).ok().and_then(|v| Isa::from_name(&v))
}

#[cfg(not(feature = "std"))]
fn requested() -> Option<Isa> {
    None
}

#[cfg(all(target_arch = "x86_64", feature = "std"))]
fn avx2_fma_available() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

#[cfg(all(target_arch = "x86_64", not(feature = "std")))]
fn avx2_fma_available() -> bool {
    cfg!(all(target_feature = "avx2", target_feature = "fma"))
}

#[cfg(not(target_arch = "x86_64"))]
fn avx2_fma_available() -> bool {
    false
}

/// Output channels one pass of the blocked depth convolution computes.
pub(crate) const CONV_OC_BLOCK: usize = 4;
/// Candidates per vector chunk of the blocked depth convolution.
pub(crate) const CONV_LANES: usize = 8;

/// The `(3,1,1)` depth convolution of one output pixel for one block of
/// [`CONV_OC_BLOCK`] output channels, vectorised along the candidates:
///
/// `acc[o][l] = bias[o] + sum_t sum_g w[(t G + g) OB + o] column[g P + l + t]`
///
/// for `l < dp` (`dp` a multiple of [`CONV_LANES`]), summed in `(t, g)` order. `column` holds
/// `G` rows of stride `P >= dp + 2`, each zero-padded by one candidate in front and to `dp + 1`
/// behind (so every read is in range and the depth padding is the zeros). `acc` is
/// `OB x dp`, row-major.
///
/// # Errors
/// `LengthMismatch` if the slices do not have those lengths (checked before any work).
pub(crate) fn conv_depth_block(
    isa: Isa,
    w: &[f32],
    column: &[f32],
    (g_count, stride, dp): (usize, usize, usize),
    bias: [f32; CONV_OC_BLOCK],
    acc: &mut [f32],
) -> Result<()> {
    check_block(w, column, (g_count, stride, dp), acc)?;
    match isa.checked()? {
        Isa::Scalar | Isa::Portable => {
            conv_depth_block_portable(w, column, (g_count, stride, dp), bias, acc);
        }
        Isa::Avx2Fma => {
            #[cfg(target_arch = "x86_64")]
            x86::conv_depth_block(w, column, (g_count, stride, dp), bias, acc);
        }
        Isa::Neon => {
            #[cfg(target_arch = "aarch64")]
            neon::conv_depth_block(w, column, (g_count, stride, dp), bias, acc);
        }
    }
    Ok(())
}

/// The lengths [`conv_depth_block`] documents.
fn check_block(
    w: &[f32],
    column: &[f32],
    (g_count, stride, dp): (usize, usize, usize),
    acc: &[f32],
) -> Result<()> {
    let bad = |what, got, expected| {
        Err(Error::Shape(ShapeError::LengthMismatch {
            what,
            got,
            expected,
        }))
    };
    let w_len = g_count.saturating_mul(3).saturating_mul(CONV_OC_BLOCK);
    if w.len() != w_len {
        return bad("depth conv block weights", w.len(), w_len);
    }
    if !dp.is_multiple_of(CONV_LANES) || stride < dp.saturating_add(2) {
        return bad("depth conv block row stride", stride, dp.saturating_add(2));
    }
    let col_len = g_count.saturating_mul(stride);
    if column.len() != col_len {
        return bad("depth conv block column", column.len(), col_len);
    }
    let acc_len = CONV_OC_BLOCK.saturating_mul(dp);
    if acc.len() != acc_len {
        return bad("depth conv block accumulators", acc.len(), acc_len);
    }
    Ok(())
}

/// [`conv_depth_block`] in portable Rust: fixed-size accumulator blocks LLVM keeps in vector
/// registers. Adds in the reference's order, so without FMA contraction it rounds like the
/// scalar reference.
fn conv_depth_block_portable(
    w: &[f32],
    column: &[f32],
    (g_count, stride, dp): (usize, usize, usize),
    bias: [f32; CONV_OC_BLOCK],
    acc: &mut [f32],
) {
    for l0 in (0..dp).step_by(CONV_LANES) {
        let mut a = [[0.0f32; CONV_LANES]; CONV_OC_BLOCK];
        for (row, b) in a.iter_mut().zip(bias) {
            *row = [b; CONV_LANES];
        }
        for t in 0..3 {
            for g in 0..g_count {
                let Some(v) = column.get(g * stride + l0 + t..g * stride + l0 + t + CONV_LANES)
                else {
                    continue;
                };
                let at = (t * g_count + g) * CONV_OC_BLOCK;
                let Some(wv) = w
                    .get(at..at + CONV_OC_BLOCK)
                    .and_then(|s| s.first_chunk::<CONV_OC_BLOCK>())
                else {
                    continue;
                };
                for (row, &wo) in a.iter_mut().zip(wv) {
                    for (x, &vi) in row.iter_mut().zip(v) {
                        *x += wo * vi;
                    }
                }
            }
        }
        for (o, row) in a.iter().enumerate() {
            if let Some(dst) = acc.get_mut(o * dp + l0..o * dp + l0 + CONV_LANES) {
                dst.copy_from_slice(row);
            }
        }
    }
}
