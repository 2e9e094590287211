//! Arena: plans match real consumption, misaligned bases, scopes, zero-length buffers, typed
//! errors, and results that do not depend on the arena's previous contents.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use adr_mvs_kernel::arena::{AlignedBytes, Arena, ArenaPlan, ARENA_ALIGN};
use adr_mvs_kernel::error::{Error, ShapeError};
use common::Rng;
use half::f16;

/// A byte buffer whose first byte sits at `offset` mod 16.
struct Buf {
    storage: Vec<u128>,
    offset: usize,
    len: usize,
}

impl Buf {
    fn new(len: usize, offset: usize) -> Self {
        Buf {
            storage: vec![0; (len + offset) / 16 + 2],
            offset,
            len,
        }
    }
    fn bytes(&mut self) -> &mut [u8] {
        let all: &mut [u8] = bytemuck::cast_slice_mut(&mut self.storage);
        &mut all[self.offset..self.offset + self.len]
    }
}

/// One step of a random allocation script.
#[derive(Clone, Copy, Debug)]
enum Op {
    /// (element kind 0..4, count, requested alignment)
    Alloc(usize, usize, usize),
    Open,
    Close,
}

const KINDS: [(usize, usize); 5] = [(1, 1), (1, 1), (2, 2), (4, 4), (8, 8)]; // u8 i8 f16 f32 u64

fn random_script(rng: &mut Rng) -> Vec<Op> {
    let mut ops = vec![];
    let mut depth = 0;
    for _ in 0..rng.below(24) {
        match rng.below(6) {
            0 if depth < 4 => {
                ops.push(Op::Open);
                depth += 1;
            }
            1 if depth > 0 => {
                ops.push(Op::Close);
                depth -= 1;
            }
            _ => {
                let kind = rng.below(5);
                let count = [0, 1, 2, 3, 7, 16, 33, 100][rng.below(8)];
                let align = [1, 2, 4, 8, 16][rng.below(5)].max(KINDS[kind].1);
                ops.push(Op::Alloc(kind, count, align));
            }
        }
    }
    ops.extend(std::iter::repeat_n(Op::Close, depth));
    ops
}

/// The plan for a script, built the way firmware would build it.
fn plan_of(ops: &[Op]) -> ArenaPlan {
    fn go(ops: &[Op], at: &mut usize, mut plan: ArenaPlan) -> ArenaPlan {
        while *at < ops.len() {
            let op = ops[*at];
            *at += 1;
            match op {
                Op::Alloc(k, n, a) => plan = plan.buffer(n, KINDS[k].0, a),
                Op::Open => {
                    let child = go(ops, at, plan.child());
                    plan = plan.join(child);
                }
                Op::Close => return plan,
            }
        }
        plan
    }
    go(ops, &mut 0, ArenaPlan::new())
}

/// Run a script; check every buffer's length and real alignment. `exact` additionally checks
/// that `used` tracks the plan's end after every step (true for a 16-aligned base).
fn replay(
    arena: &mut Arena<'_>,
    ops: &[Op],
    at: &mut usize,
    mut plan: ArenaPlan,
    exact: bool,
) -> ArenaPlan {
    while *at < ops.len() {
        let op = ops[*at];
        *at += 1;
        match op {
            Op::Alloc(k, n, a) => {
                plan = plan.buffer(n, KINDS[k].0, a);
                let (ptr, len) = match k {
                    0 => {
                        let s = arena.alloc_aligned::<u8>(n, a).unwrap();
                        (s.as_ptr() as usize, s.len())
                    }
                    1 => {
                        let s = arena.alloc_aligned::<i8>(n, a).unwrap();
                        (s.as_ptr() as usize, s.len())
                    }
                    2 => {
                        let s = arena.alloc_aligned::<f16>(n, a).unwrap();
                        (s.as_ptr() as usize, s.len())
                    }
                    3 => {
                        let s = arena.alloc_aligned::<f32>(n, a).unwrap();
                        (s.as_ptr() as usize, s.len())
                    }
                    _ => {
                        let s = arena.alloc_aligned::<u64>(n, a).unwrap();
                        (s.as_ptr() as usize, s.len())
                    }
                };
                assert_eq!(len, n);
                if n > 0 {
                    assert_eq!(ptr % a, 0, "buffer not aligned to {a}");
                }
            }
            Op::Open => {
                let before = arena.used();
                let child_plan = {
                    let mut child = arena.scope();
                    replay(&mut child, ops, at, plan.child(), exact)
                };
                plan = plan.join(child_plan);
                assert_eq!(arena.used(), before, "scope did not release");
            }
            Op::Close => return plan,
        }
        if exact {
            assert_eq!(arena.used(), plan.end());
        }
    }
    plan
}

#[test]
fn plan_bytes_equal_actual_consumption() {
    let mut rng = Rng::new(1);
    for case in 0..500 {
        let ops = random_script(&mut rng);
        let plan = plan_of(&ops);
        assert!(!plan.is_poisoned());
        let mut buf = Buf::new(plan.bytes(), 0);
        let mut arena = Arena::new(buf.bytes());
        arena.check(&plan).unwrap();
        let replayed = replay(&mut arena, &ops, &mut 0, ArenaPlan::new(), true);
        assert_eq!(replayed, plan, "case {case}");
        assert_eq!(arena.high_water(), plan.bytes(), "case {case}: {ops:?}");
        assert_eq!(arena.used(), plan.end());
    }
}

#[test]
fn misaligned_bases_fit_plan_plus_base_padding() {
    let mut rng = Rng::new(2);
    for case in 0..300 {
        let ops = random_script(&mut rng);
        let plan = plan_of(&ops);
        for offset in 0..ARENA_ALIGN {
            let pad = (ARENA_ALIGN - offset) % ARENA_ALIGN;
            let len = plan.bytes() + pad;
            let mut buf = Buf::new(len, offset);
            let mut arena = Arena::new(buf.bytes());
            assert_eq!(arena.available_for_plan(), plan.bytes());
            arena.check(&plan).unwrap();
            replay(&mut arena, &ops, &mut 0, ArenaPlan::new(), offset == 0);
            assert!(arena.high_water() <= len, "case {case} offset {offset}");

            // One byte less: the check refuses, reporting what the misaligned base leaves.
            if plan.bytes() > 0 {
                let mut buf = Buf::new(len - 1, offset);
                let arena = Arena::new(buf.bytes());
                assert_eq!(
                    arena.check(&plan),
                    Err(Error::ArenaTooSmall {
                        need: plan.bytes(),
                        have: (len - 1).saturating_sub(pad),
                    })
                );
            }
        }
    }
}

#[test]
fn scope_releases_to_parent() {
    let mut buf = AlignedBytes::<256>::new();
    let mut arena = Arena::new(buf.as_mut_slice());
    let keep = arena.alloc::<f32>(4).unwrap();
    keep.fill(1.5);
    let first_scratch = {
        let mut s = arena.scope();
        let a = s.alloc::<u8>(3).unwrap();
        let b = s.alloc::<f32>(10).unwrap();
        {
            let mut inner = s.scope();
            inner.alloc::<u8>(100).unwrap();
            assert_eq!(inner.used(), 16 + 3 + 1 + 40 + 100);
        }
        assert_eq!(s.used(), 16 + 3 + 1 + 40);
        let _ = b;
        a.as_ptr() as usize
    };
    assert_eq!(arena.used(), 16);
    assert_eq!(arena.high_water(), 160);
    // The released bytes are handed out again from the same address.
    let again = arena.alloc::<u8>(1).unwrap();
    assert_eq!(again.as_ptr() as usize, first_scratch);
    assert_eq!(keep, &[1.5; 4]);
    assert_eq!(arena.remaining(), 256 - 17);
    assert_eq!(arena.capacity(), 256);
}

#[test]
fn zero_length_allocations_consume_nothing() {
    let mut buf = Buf::new(8, 3);
    let mut arena = Arena::new(buf.bytes());
    assert!(arena.alloc::<f32>(0).unwrap().is_empty());
    assert!(arena.alloc_aligned::<u8>(0, 16).unwrap().is_empty());
    assert!(arena.alloc_zeroed::<f16>(0).unwrap().is_empty());
    assert_eq!(arena.used(), 0);
    assert_eq!(arena.high_water(), 0);
    let plan = ArenaPlan::new().with::<f32>(0).with_aligned::<u8>(0, 16);
    assert_eq!((plan.bytes(), plan.buffers()), (0, 0));
    // Even an empty arena serves them.
    let mut arena = Arena::new(&mut []);
    assert!(arena.alloc::<f32>(0).unwrap().is_empty());
    arena.check(&plan).unwrap();
}

#[test]
fn allocation_failures_are_typed_errors() {
    let mut buf = AlignedBytes::<32>::new();
    let mut arena = Arena::new(buf.as_mut_slice());
    arena.alloc::<u8>(1).unwrap();
    // 3 bytes of padding + 32 > 31 remaining.
    assert_eq!(
        arena.alloc::<f32>(8),
        Err(Error::ArenaTooSmall { need: 36, have: 32 })
    );
    // A failed request consumes nothing.
    assert_eq!(arena.used(), 1);
    assert_eq!(
        arena.alloc::<f32>(usize::MAX / 2),
        Err(Error::Shape(ShapeError::Overflow))
    );
    assert!(matches!(
        arena.alloc_aligned::<u8>(1, 3),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(
        arena.alloc::<()>(1),
        Err(Error::InvalidParameter { .. })
    ));
    // The rest is still usable.
    assert_eq!(arena.alloc::<f32>(7).unwrap().len(), 7);
    assert_eq!(arena.used(), 32);
    assert!(matches!(
        arena.alloc::<u8>(1),
        Err(Error::ArenaTooSmall { need: 33, have: 32 })
    ));
}

#[test]
fn poisoned_plans_never_fit() {
    let too_aligned = ArenaPlan::new().buffer(1, 1, 32);
    assert!(too_aligned.is_poisoned());
    assert_eq!(too_aligned.bytes(), usize::MAX);
    let not_pow2 = ArenaPlan::new().buffer(1, 1, 3);
    assert!(not_pow2.is_poisoned());
    let overflow = ArenaPlan::new().with::<f32>(usize::MAX / 2);
    assert!(overflow.is_poisoned());
    let overflow_sum = ArenaPlan::new().with::<u8>(usize::MAX).with::<u8>(1);
    assert!(overflow_sum.is_poisoned());
    let child = ArenaPlan::new().child().buffer(1, 1, 64);
    assert!(ArenaPlan::new().join(child).is_poisoned());
    let mut buf = AlignedBytes::<64>::new();
    let arena = Arena::new(buf.as_mut_slice());
    assert_eq!(
        arena.check(&overflow),
        Err(Error::ArenaTooSmall {
            need: usize::MAX,
            have: 64
        })
    );
}

// A plan evaluated at compile time sizes a static buffer.
const PIPELINE_PLAN: ArenaPlan = {
    let outputs = ArenaPlan::new().with::<f32>(N).with::<u32>(8);
    let stage1 = outputs.child().with::<f32>(N).with::<f16>(N).with::<i8>(N);
    let stage2 = outputs.child().with::<f32>(4);
    outputs.join(stage1).join(stage2)
};
const N: usize = 37;

/// A small multi-buffer pipeline that reads only what it wrote (or asked to be zeroed).
fn pipeline(buf: &mut [u8], x: &[f32]) -> (Vec<u32>, [u32; 8], usize) {
    let mut arena = Arena::new(buf);
    arena.check(&PIPELINE_PLAN).unwrap();
    let y = arena.alloc::<f32>(N).unwrap(); // fully written below
    let hist = arena.alloc_zeroed::<u32>(8).unwrap(); // accumulated: must start at zero
    {
        let mut s = arena.scope();
        let sq = s.alloc::<f32>(N).unwrap();
        let h = s.alloc::<f16>(N).unwrap();
        let q = s.alloc::<i8>(N).unwrap();
        for i in 0..N {
            sq[i] = x[i] * x[i];
            h[i] = f16::from_f32(x[i]);
            q[i] = (x[i] * 50.0).round().clamp(-127.0, 127.0) as i8;
        }
        for i in 0..N {
            y[i] = sq[i] + h[i].to_f32() * f32::from(q[i]);
            hist[(q[i] as u8 >> 5) as usize] += 1;
        }
    }
    {
        let mut s = arena.scope();
        let acc = s.alloc_filled::<f32>(4, 0.0).unwrap();
        for (i, v) in y.iter().enumerate() {
            acc[i % 4] += v;
        }
        y[0] += acc.iter().sum::<f32>();
    }
    let out = y.iter().map(|v| v.to_bits()).collect();
    (out, hist.try_into().unwrap(), arena.high_water())
}

#[test]
fn garbage_filled_arena_gives_bit_identical_results() {
    let mut rng = Rng::new(3);
    let x = rng.vec(N, -2.0, 2.0);
    let mut clean = AlignedBytes::<{ PIPELINE_PLAN.bytes() }>::new();
    let (want, want_hist, peak) = pipeline(clean.as_mut_slice(), &x);
    assert_eq!(peak, PIPELINE_PLAN.bytes());
    assert_eq!(want_hist.iter().sum::<u32>() as usize, N);
    for seed in 0..8 {
        let mut dirty = AlignedBytes::<{ PIPELINE_PLAN.bytes() }>::new();
        let mut g = Rng::new(100 + seed);
        g.fill_bytes(dirty.as_mut_slice());
        if seed == 0 {
            dirty.as_mut_slice().fill(0xFF); // all-NaN f32 patterns
        }
        let (got, hist, _) = pipeline(dirty.as_mut_slice(), &x);
        assert_eq!(got, want, "seed {seed}");
        assert_eq!(hist, want_hist);
    }
    // Independent f64 oracle for y[1..].
    for i in 1..N {
        let xi = f64::from(x[i]);
        let q = (xi * 50.0).round().clamp(-127.0, 127.0);
        let hx = f64::from(f16::from_f32(x[i]).to_f32());
        let oracle = xi * xi + hx * q;
        let got = f64::from(f32::from_bits(want[i]));
        assert!(
            (got - oracle).abs() <= 1e-5 * (1.0 + oracle.abs()),
            "{i}: {got} vs {oracle}"
        );
    }
}

#[test]
fn alloc_returns_previous_bytes_and_zeroed_variants_clear_them() {
    let mut buf = AlignedBytes::<64>::new();
    buf.as_mut_slice().fill(0xAB);
    let mut arena = Arena::new(buf.as_mut_slice());
    // Documented: `alloc` does not clear.
    assert!(arena.alloc::<u8>(8).unwrap().iter().all(|&b| b == 0xAB));
    assert!(arena
        .alloc_zeroed::<f32>(4)
        .unwrap()
        .iter()
        .all(|&v| v == 0.0));
    assert_eq!(arena.alloc_filled::<i8>(3, -7).unwrap(), &[-7, -7, -7]);
    let src = [f16::from_f32(1.0), f16::from_f32(-2.5)];
    assert_eq!(arena.alloc_copy(&src).unwrap(), &src);
}
