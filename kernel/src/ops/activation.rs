//! Element-wise activations over slices: ReLU, sigmoid, softplus, tanh, exact GELU.
//!
//! Each activation is a value of [`Activation`] (so a layer can carry its activation as data)
//! and has an in-place free function (`relu_inplace`, ...). The scalar maths is in
//! [`crate::math`]; see `docs/numerics.md` for its measured accuracy. Activations are pure
//! per-element maps, so the layout of the slice does not matter.
//!
//! Non-finite inputs never panic: NaN stays NaN, and infinities map to the function's limits
//! (`relu(-inf) = 0`, `sigmoid(-inf) = 0`, `softplus(+inf) = +inf`, `gelu(-inf) = -0`).

use crate::error::{Result, ShapeError};
use crate::math;
use crate::simd::{run_task, Isa, VectorTask, Vectors};

/// An element-wise activation function.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Activation {
    /// `max(x, 0)`; NaN passes through, as in PyTorch.
    Relu,
    /// Logistic sigmoid `1 / (1 + e^-x)`.
    Sigmoid,
    /// Softplus `ln(1 + e^x)`, PyTorch defaults (beta 1, identity above 20).
    Softplus,
    /// Hyperbolic tangent.
    Tanh,
    /// Exact (erf-form) GELU, PyTorch's default.
    Gelu,
}

impl Activation {
    /// Every activation, in a fixed order (for registries and tests).
    pub const ALL: [Activation; 5] = [
        Activation::Relu,
        Activation::Sigmoid,
        Activation::Softplus,
        Activation::Tanh,
        Activation::Gelu,
    ];

    /// The operator name used in registries: `"relu"`, `"sigmoid"`, `"softplus"`, `"tanh"`,
    /// `"gelu"`.
    pub const fn name(self) -> &'static str {
        match self {
            Activation::Relu => "relu",
            Activation::Sigmoid => "sigmoid",
            Activation::Softplus => "softplus",
            Activation::Tanh => "tanh",
            Activation::Gelu => "gelu",
        }
    }

    /// The activation applied to one value.
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Relu => relu(x),
            Activation::Sigmoid => math::sigmoid(x),
            Activation::Softplus => math::softplus(x),
            Activation::Tanh => math::tanh(x),
            Activation::Gelu => math::gelu(x),
        }
    }

    /// Apply in place to every element of `x`.
    pub fn apply_inplace(self, x: &mut [f32]) {
        // One match per slice, not per element, so each loop is a tight map.
        match self {
            Activation::Relu => map_inplace(x, relu),
            Activation::Sigmoid => map_inplace(x, math::sigmoid),
            Activation::Softplus => map_inplace(x, math::softplus),
            Activation::Tanh => map_inplace(x, math::tanh),
            // The best instruction set is available by construction; were it not, the
            // scalar map gives the same bits.
            Activation::Gelu => {
                if gelu_inplace_with(Isa::best(), x).is_err() {
                    map_inplace(x, math::gelu);
                }
            }
        }
    }

    /// Write `f(input[i])` to `output[i]`.
    ///
    /// # Errors
    /// `Shape(LengthMismatch)` if `output.len() != input.len()`; `output` is then untouched.
    pub fn apply_into(self, input: &[f32], output: &mut [f32]) -> Result<()> {
        if output.len() != input.len() {
            return Err(ShapeError::LengthMismatch {
                what: "activation output",
                got: output.len(),
                expected: input.len(),
            }
            .into());
        }
        match self {
            Activation::Relu => map_into(input, output, relu),
            Activation::Sigmoid => map_into(input, output, math::sigmoid),
            Activation::Softplus => map_into(input, output, math::softplus),
            Activation::Tanh => map_into(input, output, math::tanh),
            Activation::Gelu => map_into(input, output, math::gelu),
        }
        Ok(())
    }
}

/// ReLU of one value. `x < 0` is false for NaN, so NaN passes through (PyTorch does the same).
#[inline(always)]
pub(crate) fn relu(x: f32) -> f32 {
    if x < 0.0 {
        0.0
    } else {
        x
    }
}

#[inline(always)]
fn map_inplace(x: &mut [f32], f: impl Fn(f32) -> f32) {
    for v in x {
        *v = f(*v);
    }
}

#[inline(always)]
fn map_into(input: &[f32], output: &mut [f32], f: impl Fn(f32) -> f32) {
    for (o, &v) in output.iter_mut().zip(input) {
        *o = f(v);
    }
}

/// ReLU in place.
pub fn relu_inplace(x: &mut [f32]) {
    Activation::Relu.apply_inplace(x);
}

/// Sigmoid in place.
pub fn sigmoid_inplace(x: &mut [f32]) {
    Activation::Sigmoid.apply_inplace(x);
}

/// Softplus (beta 1, threshold 20) in place.
pub fn softplus_inplace(x: &mut [f32]) {
    Activation::Softplus.apply_inplace(x);
}

/// Tanh in place.
pub fn tanh_inplace(x: &mut [f32]) {
    Activation::Tanh.apply_inplace(x);
}

/// Exact GELU in place.
pub fn gelu_inplace(x: &mut [f32]) {
    Activation::Gelu.apply_inplace(x);
}

/// [`gelu_inplace`] on a chosen instruction set: the `erfc` of eight values at a time
/// (`Vectors::erfc8`, each lane `math::erfc`'s bits) and the rest as [`math::gelu`] writes
/// it, so every variant gives the same bits.
///
/// # Errors
/// `Unsupported` for an instruction set this CPU cannot run; `x` is then untouched.
pub fn gelu_inplace_with(isa: Isa, x: &mut [f32]) -> Result<()> {
    run_task(isa, Gelu { x })
}

/// [`gelu_inplace_with`]'s slice, as a [`VectorTask`].
struct Gelu<'a> {
    x: &'a mut [f32],
}

impl VectorTask for Gelu<'_> {
    type Output = ();

    #[inline(always)]
    fn run<V: Vectors>(self, v: V) {
        let (blocks, tail) = self.x.as_chunks_mut::<8>();
        for b in blocks {
            let e = v.erfc8(b.map(math::gelu_erfc_arg));
            for (x, &e) in b.iter_mut().zip(&e) {
                *x = math::gelu_from_erfc(*x, e);
            }
        }
        map_inplace(tail, math::gelu);
    }
}
