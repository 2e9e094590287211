//! Files are read only as far as they can be used: text files (cameras, `pair.txt`,
//! `index.txt`, tile grids) up to the text limit, weight blobs up to the blob limit (checked
//! on the length before reading), PFM files up to what their header says, PNG files with the
//! decoder's own buffers bounded. A huge or endless file (`/dev/zero`) is a typed error naming
//! the file and the limit, never memory until the process aborts.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod support;

use adr_mvs_host_sim::dataset::{
    decode_image, decode_normal_png, load_normal_png, Dataset, DEFAULT_MAX_TEXT_BYTES,
    MAX_PIXELS_ENV, MAX_TEXT_BYTES_ENV, PNG_CHUNK_BYTES,
};
use adr_mvs_host_sim::seams::CoreGrid;
use adr_mvs_host_sim::tiling::{ModelBlob, DEFAULT_MAX_BLOB_BYTES, MAX_BLOB_ENV};
use adr_mvs_host_sim::{pfm, SimError};
use adr_mvs_kernel::blob::crc32;
use std::path::Path;
use support::{adr_mvs, run_cli_args, synth_dataset, written_views, TempDir};

/// A sparse file of `len` bytes: no disk blocks, and reading it whole would take `len` bytes
/// of memory.
fn sparse(path: &Path, len: u64) {
    std::fs::File::create(path).unwrap().set_len(len).unwrap();
}

fn assert_format(err: SimError, path: &Path, needles: &[&str]) {
    let msg = err.to_string();
    assert!(matches!(err, SimError::Format { .. }), "{err:?}");
    assert!(msg.contains(&path.display().to_string()), "{msg}");
    for n in needles {
        assert!(msg.contains(n), "{n:?} not in {msg}");
    }
}

#[test]
fn text_files_are_read_up_to_the_text_limit() {
    let dir = TempDir::new("text");
    let data = dir.0.join("data");
    synth_dataset(&data, 1, 64, 32);
    // A camera that is endless: read to one byte past the limit, then refused.
    let cam = data.join("Cams/scene000/1/000000.txt");
    std::fs::remove_file(&cam).unwrap();
    std::os::unix::fs::symlink("/dev/zero", &cam).unwrap();
    let limit = DEFAULT_MAX_TEXT_BYTES.to_string();
    assert_format(
        Dataset::open(&data, 3).unwrap_err(),
        &cam,
        &[
            "a camera file",
            "above the limit",
            &limit,
            MAX_TEXT_BYTES_ENV,
        ],
    );
    std::fs::remove_file(&cam).unwrap();
    std::fs::write(&cam, "x").unwrap();
    // A pair file of 1 GiB: refused on its length, before any of it is read.
    let pair = data.join("pair.txt");
    sparse(&pair, 1 << 30);
    assert_format(
        Dataset::open(&data, 3).unwrap_err(),
        &pair,
        &["a pair file of 1073741824 bytes", "above the limit"],
    );
    let index = data.join("index.txt");
    sparse(&index, DEFAULT_MAX_TEXT_BYTES as u64 + 1);
    assert_format(
        Dataset::open(&data, 3).unwrap_err(),
        &index,
        &["an index file", "above the limit"],
    );
    // A tile grid beside a prediction, as eval reads it.
    let grid = dir.0.join("grid.txt");
    std::os::unix::fs::symlink("/dev/zero", &grid).unwrap();
    assert_format(
        CoreGrid::read(&grid).unwrap_err(),
        &grid,
        &["a tile grid", "above the limit"],
    );
    // The binary with the limit lowered below a camera's size: the run names the variable and
    // stops at the first camera (the dataset opens, every sample fails).
    let data2 = dir.0.join("data2");
    synth_dataset(&data2, 1, 64, 32);
    let out = dir.0.join("out");
    let r = adr_mvs(&run_cli_args(&data2, &out), &[(MAX_TEXT_BYTES_ENV, "100")]);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(r.stderr.contains("3 of 3 views failed"), "{}", r.stderr);
    assert!(
        r.stderr.contains("a camera file of") && r.stderr.contains("above the limit of 100"),
        "{}",
        r.stderr
    );
    assert!(written_views(&out).is_empty());
}

#[test]
fn a_weight_blob_above_the_limit_is_refused_on_its_length() {
    let dir = TempDir::new("blob");
    let huge = dir.0.join("huge.blob");
    sparse(&huge, DEFAULT_MAX_BLOB_BYTES as u64 + 1);
    assert_format(
        ModelBlob::read(&huge).unwrap_err(),
        &huge,
        &["a weight blob", "above the limit", MAX_BLOB_ENV],
    );
    // The committed blob is well inside the limit, and over a lowered one through the binary.
    let committed = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/edge.f32.blob");
    assert!(ModelBlob::read(&committed).is_ok());
    let data = dir.0.join("data");
    synth_dataset(&data, 1, 64, 32);
    let out = dir.0.join("out");
    let mut args = run_cli_args(&data, &out);
    args.extend(["--weights".into(), committed.into()]);
    let r = adr_mvs(&args, &[(MAX_BLOB_ENV, "1000")]);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(
        r.stderr.contains("edge.f32.blob") && r.stderr.contains("above the limit of 1000"),
        "{}",
        r.stderr
    );
    assert!(written_views(&out).is_empty());
}

#[test]
fn a_pfm_is_read_only_as_far_as_its_header_says() {
    let dir = TempDir::new("pfm");
    // 4 x 4 samples, then 8 GiB more (sparse): refused on the length, not read.
    let long = dir.0.join("long.pfm");
    let mut bytes = b"Pf\n4 4\n-1\n".to_vec();
    bytes.extend_from_slice(&[0u8; 64]);
    std::fs::write(&long, &bytes).unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&long)
        .unwrap()
        .set_len(8 << 30)
        .unwrap();
    assert_format(
        pfm::read(&long).unwrap_err(),
        &long,
        &["PFM 4x4 needs 64 data bytes, file has more"],
    );
    // The same exactly 4 x 4 reads.
    let ok = dir.0.join("ok.pfm");
    std::fs::write(&ok, &bytes).unwrap();
    assert_eq!(pfm::read(&ok).unwrap().data.len(), 16);
    // A header claiming 10^10 pixels: refused on the pixel limit.
    let big = dir.0.join("big.pfm");
    std::fs::write(&big, b"Pf\n100000 100000\n-1\n").unwrap();
    assert_format(
        pfm::read(&big).unwrap_err(),
        &big,
        &["100000x100000", "above the limit", MAX_PIXELS_ENV],
    );
    // Endless input: the header is not a PFM header, after at most 4 KiB.
    let zero = dir.0.join("zero.pfm");
    std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
    assert_format(pfm::read(&zero).unwrap_err(), &zero, &["PFM header"]);
}

fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut out = (data.len() as u32).to_be_bytes().to_vec();
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32(&body).to_be_bytes());
    out
}

/// A PNG of `w x h` pixels (`color`, `depth`) of value `fill`, with `extra` chunks after IHDR.
fn png_with(
    w: u32,
    h: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    fill: u8,
    extra: &[Vec<u8>],
) -> Vec<u8> {
    let channels = match color {
        png::ColorType::Rgb => 3,
        png::ColorType::Grayscale => 1,
        _ => unreachable!(),
    };
    let bytes = if depth == png::BitDepth::Sixteen {
        2
    } else {
        1
    };
    let mut plain = Vec::new();
    let mut enc = png::Encoder::new(&mut plain, w, h);
    enc.set_color(color);
    enc.set_depth(depth);
    let mut wr = enc.write_header().unwrap();
    wr.write_image_data(&vec![fill; (w * h) as usize * channels * bytes])
        .unwrap();
    wr.finish().unwrap();
    // Signature (8) and IHDR (25), then the extra chunks, then the rest.
    let mut out = plain[..33].to_vec();
    for c in extra {
        out.extend_from_slice(c);
    }
    out.extend_from_slice(&plain[33..]);
    out
}

#[test]
fn png_decoder_buffers_are_bounded_and_do_not_refuse_legal_images() {
    let path = Path::new("mem.png");
    // A 70 MiB text chunk (above png's default 64 MiB budget): skipped unread, the image
    // decodes.
    let mut text = b"Comment\0".to_vec();
    text.resize(70 << 20, b'a');
    let bytes = png_with(
        4,
        4,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        7,
        &[chunk(b"tEXt", &text)],
    );
    let img = decode_image(&bytes, path).unwrap();
    assert_eq!((img.width, img.height), (4, 4));
    assert!(img.data.iter().all(|&b| b == 7));
    // An eXIf chunk above the chunk budget is an error naming the budget.
    let exif = vec![0u8; PNG_CHUNK_BYTES + 1];
    let bytes = png_with(
        4,
        4,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        7,
        &[chunk(b"eXIf", &exif)],
    );
    let e = decode_image(&bytes, path).unwrap_err().to_string();
    assert!(
        e.contains("mem.png") && e.contains(&format!("budget of {PNG_CHUNK_BYTES} bytes")),
        "{e}"
    );
    // A legal 12-megapixel normal map one row high: its row (72 MB) is above png's default
    // budget, which refused it as "limits are exceeded".
    let width = 12_000_000u32;
    let bytes = png_with(
        width,
        1,
        png::ColorType::Rgb,
        png::BitDepth::Sixteen,
        0xFF,
        &[],
    );
    let n = decode_normal_png(&bytes, path).unwrap();
    assert_eq!((n.width, n.height), (width as usize, 1));
    assert!(n
        .data
        .iter()
        .all(|v| v.iter().all(|&c| (c - 1.0).abs() < 1e-6)));
    // The same from a file.
    let dir = TempDir::new("pngfile");
    let p = dir.0.join("wide.png");
    std::fs::write(&p, &bytes).unwrap();
    assert_eq!(load_normal_png(&p).unwrap().width, width as usize);
}
