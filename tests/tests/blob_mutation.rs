//! Hostile input: a valid blob (all three dtypes) mutated thousands of ways.
//!
//! - Without the CRC fixed, every mutation must be an `Err` (the CRC-32 catches all single and
//!   short-burst bit flips; earlier checks catch the rest).
//! - With the CRC recomputed (`write_checksum`), structural validation runs: nothing panics, and
//!   whatever still parses has every view in bounds and every weight readable.
//! - One crafted blob per documented `BlobError` variant, asserting the exact variant.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_kernel::blob::{
    blob_checksum, entry, write_checksum, Blob, COUNT_OFFSET, CRC_OFFSET, DATA_OFFSET_OFFSET,
    ENTRY_LEN, TABLE_OFFSET, TOTAL_LEN_OFFSET,
};
use adr_mvs_kernel::error::BlobError;
use adr_mvs_tests::{sample_blob, walk_blob, AlignedBuf, Rng};

// Table positions of the sample tensors (see `adr_mvs_tests::sample_specs`).
const F32_W: usize = 0; // [8, 3, 3, 3]
const F32_B: usize = 1; // [8]
const F16_W: usize = 2; // [5, 1, 3, 3]
const I8_W: usize = 4; // [4, 9, 3, 1, 1]
const I8_H: usize = 5; // [1, 7]
const COUNT: usize = 7;

fn base() -> Vec<u8> {
    sample_blob(11)
}

fn parse(bytes: &[u8]) -> Result<(), BlobError> {
    let buf = AlignedBuf::new(bytes);
    let blob = Blob::parse(buf.bytes())?;
    walk_blob(&blob);
    Ok(())
}

/// Parse after recomputing the CRC.
fn parse_fixed(mut bytes: Vec<u8>) -> Result<(), BlobError> {
    if write_checksum(&mut bytes).is_err() {
        return parse(&bytes);
    }
    parse(&bytes)
}

fn get_u32(b: &[u8], off: usize) -> u32 {
    u32::from_le_bytes(b[off..off + 4].try_into().unwrap())
}

fn set_u32(b: &mut [u8], off: usize, v: u32) {
    b[off..off + 4].copy_from_slice(&v.to_le_bytes());
}

fn field(i: usize, f: usize) -> usize {
    TABLE_OFFSET + i * ENTRY_LEN + f
}

/// Edit the blob, fix the CRC, parse.
fn edited(f: impl FnOnce(&mut Vec<u8>)) -> Result<(), BlobError> {
    let mut b = base();
    f(&mut b);
    parse_fixed(b)
}

#[test]
fn base_blob_is_valid() {
    let b = base();
    parse(&b).unwrap();
    assert_eq!(get_u32(&b, COUNT_OFFSET) as usize, COUNT);
    assert_eq!(get_u32(&b, CRC_OFFSET), blob_checksum(&b));
}

#[test]
fn every_truncation_is_an_error() {
    let b = base();
    for len in 0..b.len() {
        let r = parse(&b[..len]);
        assert!(
            matches!(r, Err(BlobError::Truncated { got, .. }) if got == len),
            "len {len}: {r:?}"
        );
        // Truncated but with the CRC recomputed over what is left: still an error.
        assert!(parse_fixed(b[..len].to_vec()).is_err(), "fixed len {len}");
    }
}

#[test]
fn every_single_bit_flip_is_an_error() {
    let b = base();
    let mut n = 0;
    for byte in 0..b.len() {
        for bit in 0..8 {
            let mut m = b.clone();
            m[byte] ^= 1 << bit;
            assert!(parse(&m).is_err(), "flip byte {byte} bit {bit}");
            n += 1;
        }
    }
    assert_eq!(n, b.len() * 8);
}

#[test]
fn multi_bit_flips_and_byte_overwrites_are_errors() {
    let b = base();
    let mut rng = Rng::new(1);
    for case in 0..3000 {
        let mut m = b.clone();
        let flips = 2 + rng.below(15);
        for _ in 0..flips {
            if case % 2 == 0 {
                m[rng.below(b.len())] ^= 1 << rng.below(8);
            } else {
                m[rng.below(b.len())] = rng.next_u64() as u8;
            }
        }
        if m == b {
            continue; // the edits cancelled out
        }
        assert!(parse(&m).is_err(), "case {case}");
    }
    // Bursts: a run of random bytes somewhere.
    for case in 0..1000 {
        let mut m = b.clone();
        let at = rng.below(b.len());
        let len = 1 + rng.below(64).min(b.len() - at - 1);
        let junk = rng.bytes(len);
        m[at..at + len].copy_from_slice(&junk);
        if m != b {
            assert!(parse(&m).is_err(), "burst case {case}");
        }
    }
}

#[test]
fn random_whole_blobs_are_errors() {
    let b = base();
    let mut rng = Rng::new(2);
    for case in 0..3000 {
        let len = rng.below(3000);
        let mut m = rng.bytes(len);
        if case % 2 == 1 && len >= 16 {
            // A plausible header so the length / CRC checks are reached.
            m[..6].copy_from_slice(&b[..6]);
            set_u32(&mut m, TOTAL_LEN_OFFSET, len as u32);
        }
        assert!(parse(&m).is_err(), "case {case}");
        // And with the CRC made right: must still not panic (and garbage is never valid).
        assert!(parse_fixed(m).is_err(), "fixed case {case}");
    }
}

#[test]
fn random_header_and_table_edits_with_crc_fixed_never_panic() {
    let b = base();
    let total = b.len() as u32;
    let data_start = get_u32(&b, DATA_OFFSET_OFFSET);
    let offsets: Vec<u32> = (0..COUNT)
        .map(|i| get_u32(&b, field(i, entry::DATA_OFFSET)))
        .collect();
    let mut rng = Rng::new(3);
    let (mut ok, mut err) = (0, 0);
    for _ in 0..6000 {
        let mut m = b.clone();
        for _ in 0..1 + rng.below(3) {
            // A u32-aligned field somewhere in the header, config or table.
            let table_end = TABLE_OFFSET + COUNT * ENTRY_LEN;
            let off = 4 * rng.below(table_end / 4);
            let interesting = [
                0,
                1,
                2,
                3,
                7,
                15,
                16,
                17,
                255,
                data_start,
                total,
                total - 16,
                total + 16,
                offsets[rng.below(COUNT)],
                offsets[rng.below(COUNT)] + 16,
                0x7FFF_FFFF,
                0x8000_0000,
                0xFFFF_FFF0,
                u32::MAX,
                rng.next_u64() as u32,
            ];
            let v = interesting[rng.below(interesting.len())];
            if rng.below(4) == 0 {
                // A single byte instead (dtype, rank, name bytes).
                m[off + rng.below(4)] = v as u8;
            } else {
                set_u32(&mut m, off, v);
            }
        }
        match parse_fixed(m) {
            Ok(()) => ok += 1,
            Err(_) => err += 1,
        }
    }
    eprintln!("crc-fixed random edits: {ok} parsed (and walked), {err} rejected");
    assert!(err > 0 && ok > 0);
}

#[test]
fn random_data_edits_with_crc_fixed_parse_or_report_non_finite() {
    let b = base();
    let data_start = get_u32(&b, DATA_OFFSET_OFFSET) as usize;
    let mut rng = Rng::new(4);
    for _ in 0..2000 {
        let mut m = b.clone();
        let at = data_start + rng.below(b.len() - data_start);
        m[at] = rng.next_u64() as u8;
        match parse_fixed(m) {
            Ok(()) => {}
            Err(
                BlobError::NonFiniteWeight { .. }
                | BlobError::WeightTooLarge { .. }
                | BlobError::BadScale { .. },
            ) => {}
            Err(e) => panic!("data byte {at}: unexpected {e:?}"),
        }
    }
}

#[test]
fn swapped_and_overlapping_offsets() {
    let b = base();
    let off = |i| get_u32(&b, field(i, entry::DATA_OFFSET));
    // Swapping the data offsets of every pair of tensors.
    let lens: Vec<u32> = (0..COUNT)
        .map(|i| get_u32(&b, field(i, entry::DATA_LEN)))
        .collect();
    for i in 0..COUNT {
        for j in 0..COUNT {
            if i == j {
                continue;
            }
            let r = edited(|m| {
                set_u32(m, field(i, entry::DATA_OFFSET), off(j));
                set_u32(m, field(j, entry::DATA_OFFSET), off(i));
            });
            if lens[i] == lens[j] {
                // Same size: still disjoint and in bounds, but the weights moved; a f16/f32 swap
                // can surface a non-finite value.
                assert!(
                    matches!(
                        r,
                        Ok(())
                            | Err(BlobError::NonFiniteWeight { .. })
                            | Err(BlobError::WeightTooLarge { .. })
                    ),
                    "{i}<->{j}: {r:?}"
                );
            } else {
                // A region that grows past its 16-byte padded slot overlaps its neighbour or
                // falls off the end; one that still fits its slot is valid (walked by `parse`).
                let slot = |t: usize| lens[t].next_multiple_of(16);
                if lens[i] > slot(j) || lens[j] > slot(i) {
                    assert!(r.is_err(), "{i}<->{j}: {r:?}");
                }
            }
            // Pointing one tensor at another's data always overlaps.
            let r = edited(|m| set_u32(m, field(i, entry::DATA_OFFSET), off(j)));
            assert!(r.is_err(), "{i} -> data of {j}");
        }
    }
}

#[test]
fn huge_shapes_overflow_cleanly() {
    for rank in 1..=5u8 {
        for dim in [0x7FFF_FFFFu32, 0x8000_0000, u32::MAX, 65536] {
            for i in [F32_W, F16_W, I8_W] {
                let r = edited(|m| {
                    m[field(i, entry::RANK)] = rank;
                    for k in 0..5 {
                        let v = if k < usize::from(rank) { dim } else { 0 };
                        set_u32(m, field(i, entry::SHAPE) + 4 * k, v);
                    }
                });
                assert!(
                    matches!(
                        r,
                        Err(BlobError::SizeOverflow { index }
                            | BlobError::ShapeMismatch { index, .. }) if index == i
                    ),
                    "rank {rank} dim {dim:#x} tensor {i}: {r:?}"
                );
            }
        }
    }
    // Byte length near u32::MAX matching a huge shape: out of bounds, not a wild read.
    let r = edited(|m| {
        m[field(F32_B, entry::RANK)] = 1;
        set_u32(m, field(F32_B, entry::SHAPE), 0x3FFF_FFFF);
        set_u32(m, field(F32_B, entry::DATA_LEN), 0xFFFF_FFFC);
    });
    assert_eq!(r, Err(BlobError::TensorOutOfBounds { index: F32_B }));
}

/// Offset of scale `k` of int8 tensor `i`, and of weight `k` of tensor `i`.
fn scale_at(b: &[u8], i: usize, k: usize) -> usize {
    get_u32(b, field(i, entry::SCALE_OFFSET)) as usize + 4 * k
}
fn data_at(b: &[u8], i: usize, k: usize, size: usize) -> usize {
    get_u32(b, field(i, entry::DATA_OFFSET)) as usize + size * k
}

#[test]
fn nan_and_bad_scales_and_weights() {
    // Above f32::MAX / 128, q * scale can overflow (found by the fuzzer).
    let over = f32::from_bits((f32::MAX / 128.0).to_bits() + 1);
    for v in [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        0.0,
        -0.0,
        -1.0,
        over,
        f32::MAX,
    ] {
        for k in 0..4 {
            let r = edited(|m| {
                let at = scale_at(m, I8_W, k);
                m[at..at + 4].copy_from_slice(&v.to_le_bytes());
            });
            assert_eq!(r, Err(BlobError::BadScale { index: I8_W }), "scale {v}");
        }
    }
    for v in [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::from_bits(0x7FC0_0001),
    ] {
        let r = edited(|m| {
            let at = data_at(m, F32_W, 17, 4);
            m[at..at + 4].copy_from_slice(&v.to_le_bytes());
        });
        assert_eq!(r, Err(BlobError::NonFiniteWeight { index: F32_W }));
    }
    // Finite but absurd: refused with the element's place; the bound itself is allowed.
    for (v, bad) in [
        (3e38f32, true),
        (-1.5e6, true),
        (1.0e6, false),
        (-1.0e6, false),
    ] {
        let r = edited(|m| {
            let at = data_at(m, F32_W, 17, 4);
            m[at..at + 4].copy_from_slice(&v.to_le_bytes());
        });
        if bad {
            assert_eq!(
                r,
                Err(BlobError::WeightTooLarge {
                    index: F32_W,
                    element: 17
                }),
                "{v}"
            );
        } else {
            assert_eq!(r, Ok(()), "{v}");
        }
    }
    for bits in [0x7C00u16, 0xFC00, 0x7E00, 0x7C01] {
        let r = edited(|m| {
            let at = data_at(m, F16_W, 3, 2);
            m[at..at + 2].copy_from_slice(&bits.to_le_bytes());
        });
        assert_eq!(r, Err(BlobError::NonFiniteWeight { index: F16_W }));
    }
    // The largest allowed scale with q = -128 (not written by the quantiser, but legal) stays
    // finite, and so does everything the walk reads.
    assert_eq!(
        edited(|m| {
            let at = scale_at(m, I8_W, 1);
            m[at..at + 4].copy_from_slice(&(f32::MAX / 128.0).to_le_bytes());
            let d = data_at(m, I8_W, 27, 1); // first weight of channel 1
            m[d] = 0x80;
        }),
        Ok(())
    );
    // Subnormal and tiny values are finite: accepted.
    assert_eq!(
        edited(|m| {
            let at = scale_at(m, I8_W, 0);
            m[at..at + 4].copy_from_slice(&f32::from_bits(1).to_le_bytes());
        }),
        Ok(())
    );
}

/// One crafted blob per documented variant, asserting the exact variant.
#[test]
fn every_error_variant_is_reachable() {
    let b = base();
    let total = b.len();
    let data_start = get_u32(&b, DATA_OFFSET_OFFSET) as usize;

    // Truncated: header too short, and a declared length past the end.
    assert_eq!(
        parse(&b[..50]),
        Err(BlobError::Truncated {
            got: 50,
            expected: 96
        })
    );
    assert_eq!(
        parse(&b[..total - 1]),
        Err(BlobError::Truncated {
            got: total - 1,
            expected: total
        })
    );
    // Truncated: a tensor count whose table does not fit.
    assert_eq!(
        edited(|m| set_u32(m, COUNT_OFFSET, 1000)),
        Err(BlobError::Truncated {
            got: total,
            expected: 96 + 1000 * 96
        })
    );

    let mut m = b.clone();
    m[0] = b'X';
    assert_eq!(parse(&m), Err(BlobError::BadMagic { got: *b"XDRW" }));

    let mut m = b.clone();
    m[4] = 2;
    assert_eq!(
        parse(&m),
        Err(BlobError::UnsupportedVersion {
            got: 2,
            expected: 1
        })
    );

    for off in 1..4 {
        let buf = AlignedBuf::with_offset(&b, off);
        assert_eq!(
            Blob::parse(buf.bytes()).map(|_| ()),
            Err(BlobError::MisalignedBase {
                required: 4,
                got: off
            })
        );
    }
    // 8-aligned but not 16-aligned is fine.
    let buf = AlignedBuf::with_offset(&b, 8);
    assert!(Blob::parse(buf.bytes()).is_ok());

    let mut m = b.clone();
    m.push(0);
    assert_eq!(
        parse(&m),
        Err(BlobError::TrailingBytes {
            got: total + 1,
            expected: total
        })
    );

    let mut m = b.clone();
    m[total - 1] ^= 0x10;
    let stored = get_u32(&b, CRC_OFFSET);
    assert_eq!(
        parse(&m),
        Err(BlobError::ChecksumMismatch {
            got: blob_checksum(&m),
            expected: stored
        })
    );

    // NonZeroReserved: header flags, header tail, config tail, entry fields, unused dims,
    // scale fields of a float tensor.
    assert_eq!(
        edited(|m| m[6] = 1),
        Err(BlobError::NonZeroReserved { offset: 6 })
    );
    assert_eq!(
        edited(|m| m[31] = 1),
        Err(BlobError::NonZeroReserved { offset: 31 })
    );
    assert_eq!(
        edited(|m| m[95] = 1),
        Err(BlobError::NonZeroReserved { offset: 95 })
    );
    let e = field(F32_W, 0);
    assert_eq!(
        edited(|m| m[e + entry::RESERVED0 + 1] = 1),
        Err(BlobError::NonZeroReserved { offset: e + 51 })
    );
    assert_eq!(
        edited(|m| m[e + entry::RESERVED1 + 7] = 1),
        Err(BlobError::NonZeroReserved { offset: e + 95 })
    );
    let e1 = field(F32_B, 0);
    assert_eq!(
        edited(|m| set_u32(m, e1 + entry::SHAPE + 8, 1)),
        Err(BlobError::NonZeroReserved {
            offset: e1 + entry::SHAPE + 8
        })
    );
    assert_eq!(
        edited(|m| set_u32(m, e1 + entry::SCALE_OFFSET, data_start as u32)),
        Err(BlobError::NonZeroReserved {
            offset: e1 + entry::SCALE_OFFSET
        })
    );

    // BadConfig per field.
    let cfg = |k: usize| 32 + 4 * k;
    for (k, v, name) in [
        (0, 2, "architecture"),
        (1, 0, "feature_channels"),
        (2, 1025, "drp_channels"),
        (3, 0, "unet_base_channels"),
        (4, 1, "candidates"),
        (6, 257, "candidates"),
        (7, 0, "ndr_channels"),
    ] {
        assert_eq!(
            edited(|m| set_u32(m, cfg(k), v)),
            Err(BlobError::BadConfig { field: name }),
            "config word {k}"
        );
    }

    assert_eq!(
        edited(|m| set_u32(m, DATA_OFFSET_OFFSET, data_start as u32 + 16)),
        Err(BlobError::BadDataOffset {
            got: data_start + 16,
            expected: data_start
        })
    );

    // BadName: empty, bad UTF-8, junk after the NUL padding starts.
    assert_eq!(
        edited(|m| m[e..e + 48].fill(0)),
        Err(BlobError::BadName { index: F32_W })
    );
    assert_eq!(
        edited(|m| m[e] = 0xC3),
        Err(BlobError::BadName { index: F32_W })
    );
    assert_eq!(
        edited(|m| m[e + 47] = b'z'),
        Err(BlobError::BadName { index: F32_W })
    );

    assert_eq!(
        edited(|m| {
            let name: Vec<u8> = m[e..e + 48].to_vec();
            m[field(I8_H, 0)..field(I8_H, 0) + 48].copy_from_slice(&name);
        }),
        Err(BlobError::DuplicateName {
            index: I8_H,
            first: F32_W
        })
    );

    assert_eq!(
        edited(|m| m[e + entry::DTYPE] = 3),
        Err(BlobError::BadDType {
            index: F32_W,
            got: 3
        })
    );

    assert_eq!(
        edited(|m| m[e + entry::RANK] = 0),
        Err(BlobError::BadShape { index: F32_W })
    );
    assert_eq!(
        edited(|m| m[e + entry::RANK] = 6),
        Err(BlobError::BadShape { index: F32_W })
    );
    assert_eq!(
        edited(|m| set_u32(m, e + entry::SHAPE + 4, 0)),
        Err(BlobError::BadShape { index: F32_W })
    );

    assert_eq!(
        edited(|m| {
            m[e + entry::RANK] = 5;
            for k in 0..5 {
                set_u32(m, e + entry::SHAPE + 4 * k, u32::MAX);
            }
        }),
        Err(BlobError::SizeOverflow { index: F32_W })
    );

    assert_eq!(
        edited(|m| set_u32(m, e + entry::SHAPE, 7)),
        Err(BlobError::ShapeMismatch {
            index: F32_W,
            got: 8 * 27 * 4,
            expected: 7 * 27 * 4
        })
    );
    // Changing dtype f32 -> f16 without changing the length.
    assert_eq!(
        edited(|m| m[e1 + entry::DTYPE] = 1),
        Err(BlobError::ShapeMismatch {
            index: F32_B,
            got: 32,
            expected: 16
        })
    );

    let ei = field(I8_W, 0);
    assert_eq!(
        edited(|m| set_u32(m, ei + entry::SCALE_COUNT, 3)),
        Err(BlobError::ScaleCount {
            index: I8_W,
            got: 3,
            expected: 4
        })
    );
    assert_eq!(
        edited(|m| set_u32(m, e1 + entry::SCALE_COUNT, 8)),
        Err(BlobError::ScaleCount {
            index: F32_B,
            got: 8,
            expected: 0
        })
    );

    // TensorOutOfBounds: data inside the table, data past the end, scales past the end.
    assert_eq!(
        edited(|m| set_u32(m, e + entry::DATA_OFFSET, 16)),
        Err(BlobError::TensorOutOfBounds { index: F32_W })
    );
    assert_eq!(
        edited(|m| set_u32(m, e + entry::DATA_OFFSET, (total - 16) as u32)),
        Err(BlobError::TensorOutOfBounds { index: F32_W })
    );
    assert_eq!(
        edited(|m| set_u32(m, ei + entry::SCALE_OFFSET, 0xFFFF_FFF0)),
        Err(BlobError::TensorOutOfBounds { index: I8_W })
    );

    let d0 = get_u32(&b, e + entry::DATA_OFFSET) as usize;
    assert_eq!(
        edited(|m| set_u32(m, e + entry::DATA_OFFSET, d0 as u32 + 4)),
        Err(BlobError::Misaligned {
            index: F32_W,
            offset: d0 + 4
        })
    );
    let s4 = get_u32(&b, ei + entry::SCALE_OFFSET) as usize;
    assert_eq!(
        edited(|m| set_u32(m, ei + entry::SCALE_OFFSET, s4 as u32 + 8)),
        Err(BlobError::Misaligned {
            index: I8_W,
            offset: s4 + 8
        })
    );

    // Overlap: a later tensor's data on an earlier one's; an int8 tensor's scales on its own
    // data; a later tensor's scales on an earlier tensor's data.
    assert_eq!(
        edited(|m| set_u32(m, e1 + entry::DATA_OFFSET, d0 as u32 + 16)),
        Err(BlobError::Overlap { a: F32_W, b: F32_B })
    );
    let d4 = get_u32(&b, ei + entry::DATA_OFFSET);
    assert_eq!(
        edited(|m| set_u32(m, ei + entry::SCALE_OFFSET, d4)),
        Err(BlobError::Overlap { a: I8_W, b: I8_W })
    );
    assert_eq!(
        edited(|m| set_u32(m, field(I8_H, entry::SCALE_OFFSET), d0 as u32)),
        Err(BlobError::Overlap { a: F32_W, b: I8_H })
    );

    assert_eq!(
        edited(|m| {
            let at = scale_at(m, I8_H, 0);
            m[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        }),
        Err(BlobError::BadScale { index: I8_H })
    );
    assert_eq!(
        edited(|m| {
            let at = data_at(m, F32_B, 7, 4);
            m[at..at + 4].copy_from_slice(&f32::INFINITY.to_le_bytes());
        }),
        Err(BlobError::NonFiniteWeight { index: F32_B })
    );

    // Every variant's Display is non-empty (and does not panic).
    for e in [
        BlobError::Overlap { a: 1, b: 2 },
        BlobError::MisalignedBase {
            required: 4,
            got: 1,
        },
        BlobError::BadConfig { field: "x" },
    ] {
        assert!(!e.to_string().is_empty());
    }
}
