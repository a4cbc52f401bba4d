//! Bounded fuzzing of every decoder that reads what a user or another process hands
//! over: `map.bin`, the TUM text files, the `--config` file, PNG images and the IPC
//! headers. Each gets arbitrary and mutated inputs and must answer `Ok` or `Err`,
//! never panic or allocate without bound (the whole file runs in seconds; set
//! `RVIPE_FUZZ_CASES` for a long run).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use rvipe_formats::tum;
use rvipe_ipc::{FeaturesHeader, FrameHeader, Header};
use rvipe_slam::map::{MapConfig, VoxelMap};
use std::path::{Path, PathBuf};

/// `default` cases, or `RVIPE_FUZZ_CASES` for a long run
/// (`RVIPE_FUZZ_CASES=100000 cargo test --release -p rvipe-tests --test fuzz_inputs`).
fn cases(default: u32) -> u32 {
    std::env::var("RVIPE_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rvipe-fuzz-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small valid map's bytes.
fn map_bytes() -> Vec<u8> {
    let mut map = VoxelMap::new(
        MapConfig {
            voxel: 0.1,
            ..MapConfig::default()
        },
        0,
    );
    map.set_features("fuzz");
    map.encode()
}

/// A small valid PNG's bytes.
fn png_bytes() -> Vec<u8> {
    let dir = scratch("png-seed");
    let path = dir.join("a.png");
    tum::write_png(
        &path,
        4,
        3,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &[7u8; 36],
    )
    .unwrap();
    std::fs::read(&path).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(256), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn map_bin_decoding_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = VoxelMap::decode(&bytes);
    }

    #[test]
    fn a_damaged_map_bin_is_refused(at in any::<prop::sample::Index>(), bit in 0u8..8, cut in any::<prop::sample::Index>()) {
        let good = map_bytes();
        let mut flipped = good.clone();
        let i = at.index(good.len());
        flipped[i] ^= 1 << bit;
        prop_assert!(VoxelMap::decode(&flipped).is_err(), "byte {i} bit {bit} flipped, accepted");
        let short = &good[..cut.index(good.len())];
        prop_assert!(VoxelMap::decode(short).is_err());
    }

    #[test]
    fn tum_text_parsing_never_panics(text in "([0-9eE.+-]{0,8}[ ,\t]{0,2}){0,10}(\n[#a-z0-9. ]{0,20}){0,4}") {
        let path = Path::new("fuzz.txt");
        let _ = tum::parse_trajectory(&text, path);
        if let Ok(list) = tum::parse_file_list(&text, path) {
            prop_assert!(list.windows(2).all(|w| w[0].0 < w[1].0), "stamps increase");
        }
    }

    #[test]
    fn ipc_headers_never_panic(
        seq in any::<u64>(), width in any::<u32>(), height in any::<u32>(),
        format in any::<u32>(), stride in any::<u32>(), dim in any::<u32>(),
        status in any::<u32>(), fx in any::<f32>(), len in any::<usize>(),
    ) {
        let frame = FrameHeader { seq, width, height, pixel_format: format, stride, ..FrameHeader::default() };
        let _ = frame.validate(len);
        let _ = frame.validate(frame.payload_len());
        let features = FeaturesHeader {
            seq, width, height, dim, status, intrinsics: [fx, fx, 1.0, 1.0], ..FeaturesHeader::default()
        };
        let _ = features.validate(len);
    }
}

proptest! {
    // Each case writes a file: fewer cases.
    #![proptest_config(ProptestConfig { cases: cases(64), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn png_decoding_never_panics_nor_allocates_what_a_header_claims(
        at in any::<prop::sample::Index>(), byte in any::<u8>(),
        width in any::<u32>(), height in any::<u32>(),
    ) {
        let dir = scratch("png");
        let path = dir.join("f.png");
        let mut bytes = png_bytes();
        let i = at.index(bytes.len());
        bytes[i] = byte;
        std::fs::write(&path, &bytes).unwrap();
        let _ = tum::read_rgb(&path);
        // The IHDR's size fields (bytes 16..24), with its CRC left stale or made right.
        let mut bytes = png_bytes();
        bytes[16..20].copy_from_slice(&width.to_be_bytes());
        bytes[20..24].copy_from_slice(&height.to_be_bytes());
        std::fs::write(&path, &bytes).unwrap();
        let _ = tum::read_rgb(&path);
        let crc = crc32(&bytes[12..29]);
        bytes[29..33].copy_from_slice(&crc.to_be_bytes());
        std::fs::write(&path, &bytes).unwrap();
        let decoded = tum::read_rgb(&path);
        if width as usize > tum::MAX_IMAGE_SIDE || height as usize > tum::MAX_IMAGE_SIDE {
            prop_assert!(decoded.is_err());
        }
    }

    #[test]
    fn config_files_never_panic(
        text in "(\\[tracker(\\.(keyframes|window|anchors|calibration|priors|flow|ba|features))?\\]\n)?([a-z_]{1,24} = [-0-9.a-z\"]{0,10}\n){0,4}"
    ) {
        let dir = scratch("config");
        let path = dir.join("c.toml");
        std::fs::write(&path, &text).unwrap();
        let _ = rvipe_daemon::config::tracker_config(Some(&path), None, None);
    }
}

/// CRC-32 (IEEE), as PNG chunks carry it.
fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

#[test]
fn a_png_claiming_100000_pixels_a_side_is_refused_before_any_allocation() {
    let mut bytes = png_bytes();
    bytes[16..20].copy_from_slice(&100_000u32.to_be_bytes());
    bytes[20..24].copy_from_slice(&100_000u32.to_be_bytes());
    let crc = crc32(&bytes[12..29]);
    bytes[29..33].copy_from_slice(&crc.to_be_bytes());
    let dir = scratch("huge");
    let path = dir.join("huge.png");
    std::fs::write(&path, &bytes).unwrap();
    let e = tum::read_rgb(&path).unwrap_err().to_string();
    assert!(e.contains("larger than"), "{e}");
}
