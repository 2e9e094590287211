//! Weight fixtures for the operator tests: one random f32 tensor held in all three storage
//! precisions, with the exact dequantised values an oracle should use for each.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::weights::Weights;
use half::f16;

/// Storage precisions under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dt {
    F32,
    F16,
    I8,
}

pub const ALL_DTYPES: [Dt; 3] = [Dt::F32, Dt::F16, Dt::I8];

/// One weight tensor, `channels` output-channel-major rows, in every precision.
pub struct WeightSet {
    pub f32s: Vec<f32>,
    pub f16s: Vec<f16>,
    pub i8s: Vec<i8>,
    /// One symmetric scale per output channel: max |w| / 127.
    pub scales: Vec<f32>,
    pub channels: usize,
}

impl WeightSet {
    pub fn new(f32s: Vec<f32>, channels: usize) -> Self {
        assert!(channels > 0 && f32s.len().is_multiple_of(channels));
        let per = f32s.len() / channels;
        let f16s = f32s.iter().map(|&v| f16::from_f32(v)).collect();
        let mut scales = Vec::with_capacity(channels);
        let mut i8s = Vec::with_capacity(f32s.len());
        for row in f32s.chunks(per.max(1)).take(channels) {
            let max = row.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let s = if max > 0.0 { max / 127.0 } else { 1.0 };
            scales.push(s);
            for &v in row {
                i8s.push((v / s).round().clamp(-127.0, 127.0) as i8);
            }
        }
        WeightSet {
            f32s,
            f16s,
            i8s,
            scales,
            channels,
        }
    }

    pub fn view(&self, dt: Dt) -> Weights<'_> {
        match dt {
            Dt::F32 => Weights::f32(&self.f32s),
            Dt::F16 => Weights::f16(&self.f16s),
            Dt::I8 => Weights::int8(&self.i8s, &self.scales).unwrap(),
        }
    }

    /// The values the kernel computes with, in f64.
    pub fn dequantised(&self, dt: Dt) -> Vec<f64> {
        let per = self.f32s.len() / self.channels;
        match dt {
            Dt::F32 => self.f32s.iter().map(|&v| f64::from(v)).collect(),
            Dt::F16 => self.f16s.iter().map(|v| f64::from(v.to_f32())).collect(),
            Dt::I8 => self
                .i8s
                .iter()
                .enumerate()
                .map(|(i, &q)| f64::from(q) * f64::from(self.scales[i / per.max(1)]))
                .collect(),
        }
    }
}
