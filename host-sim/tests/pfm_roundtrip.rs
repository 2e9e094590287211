//! PFM encode/decode: round trips, row order, endianness and bad headers.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use adr_mvs_host_sim::pfm::{self, DepthMap};
use adr_mvs_host_sim::SimError;
use std::path::Path;

fn map(width: usize, height: usize, seed: u32) -> DepthMap {
    let data = (0..width * height)
        .map(|i| (i as f32) * 0.37 + seed as f32 * 100.0 - 3.0)
        .collect();
    DepthMap {
        width,
        height,
        data,
    }
}

fn p() -> &'static Path {
    Path::new("x.pfm")
}

#[test]
fn round_trip_odd_sizes_bit_exact() {
    for (w, h) in [(1, 1), (7, 5), (3, 1), (1, 4), (13, 11)] {
        let mut m = map(w, h, 1);
        m.data[0] = f32::NAN;
        let last = m.data.len() - 1;
        m.data[last] = f32::NEG_INFINITY;
        if m.data.len() > 2 {
            m.data[1] = f32::INFINITY;
            m.data[2] = -0.0;
        }
        let bytes = pfm::encode(&m).unwrap();
        let back = pfm::decode(&bytes, p()).unwrap();
        assert_eq!((back.width, back.height), (w, h));
        let a: Vec<u32> = m.data.iter().map(|v| v.to_bits()).collect();
        let b: Vec<u32> = back.data.iter().map(|v| v.to_bits()).collect();
        assert_eq!(a, b, "{w}x{h}");
    }
}

#[test]
fn header_and_bottom_up_rows() {
    let m = map(3, 2, 0);
    let bytes = pfm::encode(&m).unwrap();
    let header = b"Pf\n3 2\n-1\n";
    assert_eq!(&bytes[..header.len()], header);
    assert_eq!(bytes.len(), header.len() + 6 * 4);
    // The first stored row is the map's bottom row.
    let first = f32::from_le_bytes(bytes[header.len()..header.len() + 4].try_into().unwrap());
    assert_eq!(first.to_bits(), m.data[3].to_bits());
}

#[test]
fn big_endian_and_loose_whitespace() {
    // Hand-made: positive scale = big-endian, spaces/CRLF in the header.
    let mut bytes = b"Pf \r\n2   1\r\n1.0\n".to_vec();
    bytes.extend_from_slice(&1.5f32.to_be_bytes());
    bytes.extend_from_slice(&(-2.25f32).to_be_bytes());
    let m = pfm::decode(&bytes, p()).unwrap();
    assert_eq!((m.width, m.height), (2, 1));
    assert_eq!(m.data, vec![1.5, -2.25]);
}

#[test]
fn file_round_trip() {
    let dir = std::env::temp_dir().join(format!("adr-pfm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("d.pfm");
    let m = map(5, 3, 2);
    pfm::write(&path, &m).unwrap();
    assert_eq!(pfm::read(&path).unwrap(), m);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn format_error(bytes: &[u8]) -> String {
    match pfm::decode(bytes, Path::new("bad.pfm")) {
        Err(e @ SimError::Format { .. }) => {
            let s = e.to_string();
            assert!(s.starts_with("bad.pfm: "), "{s}");
            s
        }
        other => panic!("expected a format error, got {other:?}"),
    }
}

#[test]
fn bad_headers_and_sizes_are_named_errors() {
    assert!(format_error(b"").contains("magic"));
    assert!(format_error(b"P5\n2 2\n255\n").contains("not a PFM"));
    assert!(format_error(b"PF\n1 1\n-1\n............").contains("3-channel"));
    assert!(format_error(b"Pf\nx 2\n-1\n").contains("width"));
    assert!(format_error(b"Pf\n2\n").contains("height"));
    assert!(format_error(b"Pf\n2 2\nabc\n").contains("scale"));
    assert!(format_error(b"Pf\n2 2\n0\n").contains("scale"));
    assert!(format_error(b"Pf\n2 2\n-1").contains("ends after the scale"));
    // Truncated and overlong payloads.
    let mut short = b"Pf\n2 2\n-1\n".to_vec();
    short.extend_from_slice(&[0u8; 12]);
    assert!(format_error(&short).contains("needs 16 data bytes, file has 12"));
    let mut long = b"Pf\n1 1\n-1\n".to_vec();
    long.extend_from_slice(&[0u8; 5]);
    assert!(format_error(&long).contains("needs 4"));
    // Zero-height maps with absurd widths are empty, not a panic.
    let m = pfm::decode(b"Pf\n18446744073709551615 0\n-1\n", Path::new("z.pfm")).unwrap();
    assert!(m.data.is_empty());
    // Sizes whose byte count overflows.
    assert!(format_error(b"Pf\n18446744073709551615 3\n-1\n").contains("overflows"));
}

#[test]
fn missing_file_is_an_io_error_naming_it() {
    let e = pfm::read("/nonexistent/dir/a.pfm").unwrap_err();
    assert!(matches!(e, SimError::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/dir/a.pfm"));
}

#[test]
fn inconsistent_map_does_not_encode() {
    let m = DepthMap {
        width: 3,
        height: 3,
        data: vec![0.0; 8],
    };
    assert!(pfm::encode(&m).is_err());
}

#[test]
fn mutated_files_never_panic() {
    // Seeded SplitMix64: truncations and byte flips of a valid file decode or fail cleanly.
    let mut state = 0x5EED_u64;
    let mut next = || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let valid = pfm::encode(&map(5, 3, 1)).unwrap();
    let mut decoded = 0;
    for _ in 0..3000 {
        let mut bytes = valid.clone();
        let cut = (next() as usize) % (bytes.len() + 1);
        if next() % 2 == 0 {
            bytes.truncate(cut);
        }
        for _ in 0..(next() % 4) {
            if bytes.is_empty() {
                break;
            }
            let i = (next() as usize) % bytes.len().min(16);
            bytes[i] = next() as u8;
        }
        if let Ok(m) = pfm::decode(&bytes, p()) {
            assert_eq!(m.data.len(), m.width * m.height);
            decoded += 1;
        }
    }
    assert!(decoded > 0);
}
