//! Camera sources on scripted fake devices: conversion into the caller's buffer, skipped
//! bad buffers, lost streams restarted with growing back-off, a camera that is absent at
//! start or comes back changed, and the real V4L2 path's error on a missing node.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_capture::camera::{
    Backoff, CameraFormat, CameraSource, CameraSpec, FakeCamera, FakeStep, StreamFormat,
    rgb_to_yuyv,
};
use rvipe_capture::{CaptureError, FrameSource};
use std::time::Duration;

const W: usize = 32;
const H: usize = 16;

fn pattern(k: usize) -> Vec<u8> {
    // Pixel pairs share a colour so YUYV's shared chroma loses nothing.
    (0..W * H)
        .flat_map(|i| {
            let (x, y) = ((i % W) / 2 * 2, i / W);
            [
                (8 * x + 20 * k) as u8,
                (12 * y + 3 * x) as u8,
                (200 - 5 * y) as u8,
            ]
        })
        .collect()
}

fn spec() -> CameraSpec {
    CameraSpec::parse("/dev/video-fake:32x16@30").unwrap()
}

fn fast() -> Backoff {
    Backoff {
        initial: Duration::from_millis(1),
        max: Duration::from_millis(4),
    }
}

fn max_error(a: &[u8], b: &[u8]) -> i32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (i32::from(*x) - i32::from(*y)).abs())
        .max()
        .unwrap()
}

#[test]
fn yuyv_frames_arrive_in_order_and_bad_buffers_are_skipped() {
    let buffers = (0..3).map(|k| rgb_to_yuyv(&pattern(k), W, H)).collect();
    let script = vec![FakeStep::Frame, FakeStep::Truncated(100), FakeStep::Frame];
    let mut source =
        CameraSource::open(FakeCamera::yuyv(W, H, buffers, script), spec(), fast()).unwrap();
    assert_eq!(source.frame_size(), (W, H));
    assert!(
        source.paces_itself(),
        "a camera sets the pace, not the reader"
    );
    assert!(
        !rvipe_capture::open("sim:static_xyz:64x48")
            .unwrap()
            .paces_itself()
    );
    let mut dst = vec![0u8; 3 * W * H];
    let m = source.next_frame(&mut dst).unwrap().unwrap();
    assert_eq!(m.seq, 0);
    assert!(max_error(&dst, &pattern(0)) <= 4);
    let e = source.next_frame(&mut dst).unwrap_err();
    assert!(e.is_transient(), "{e}");
    assert!(matches!(e, CaptureError::BadBuffer { .. }), "{e}");
    let m = source.next_frame(&mut dst).unwrap().unwrap();
    assert_eq!(m.seq, 1, "a skipped buffer takes no sequence number");
    assert!(max_error(&dst, &pattern(2)) <= 4);
    assert_eq!(source.counts().bad_buffers, 1);
    assert!(matches!(
        source.next_frame(&mut dst[..10]),
        Err(CaptureError::BadDestination { .. })
    ));
}

#[test]
fn a_lost_camera_is_restarted_with_growing_backoff() {
    let buffers = vec![rgb_to_yuyv(&pattern(0), W, H)];
    let script = vec![FakeStep::Frame, FakeStep::RefuseStarts(4), FakeStep::Frame];
    let mut source =
        CameraSource::open(FakeCamera::yuyv(W, H, buffers, script), spec(), fast()).unwrap();
    let mut dst = vec![0u8; 3 * W * H];
    assert!(source.next_frame(&mut dst).unwrap().is_some());
    // The stream breaks: reported at once, then every attempt waits longer (1, 2, 4, 4 ms).
    let mut waits = Vec::new();
    let meta = loop {
        match source.next_frame(&mut dst) {
            Ok(m) => break m.unwrap(),
            Err(CaptureError::CameraUnavailable { waited, reason, .. }) => {
                assert!(!reason.is_empty());
                waits.push(waited.as_millis());
            }
            Err(e) => panic!("not transient: {e}"),
        }
        assert!(waits.len() < 20, "never came back");
    };
    assert_eq!(
        waits,
        vec![0, 1, 2, 4, 4],
        "the loss, then four refused starts"
    );
    assert_eq!(meta.seq, 1);
    let c = source.counts();
    assert_eq!(
        (c.lost, c.failed_starts, c.restarts, c.frames),
        (1, 4, 1, 2)
    );
    // After a restart the wait starts small again.
    assert!(source.next_frame(&mut dst).unwrap().is_some());
}

#[test]
fn a_camera_absent_at_start_or_back_with_another_size_is_an_error() {
    let absent = FakeCamera::yuyv(W, H, vec![], vec![FakeStep::RefuseStarts(1)]);
    let e = CameraSource::open(absent, spec(), fast()).unwrap_err();
    assert!(matches!(e, CaptureError::Camera { .. }), "{e}");
    assert!(!e.is_transient());
    assert!(e.to_string().contains("/dev/video-fake"), "{e}");

    // The same camera, but it restarts at another size (a fake whose format changes).
    #[derive(Debug)]
    struct Shrinks(FakeCamera, usize);
    impl rvipe_capture::camera::CameraDevice for Shrinks {
        fn start(
            &mut self,
            spec: &CameraSpec,
        ) -> Result<StreamFormat, rvipe_capture::camera::DeviceError> {
            self.1 += 1;
            let mut f = self.0.start(spec)?;
            if self.1 > 1 {
                f.width /= 2;
            }
            Ok(f)
        }
        fn read(
            &mut self,
            consume: &mut dyn FnMut(&[u8], Option<f64>),
        ) -> Result<(), rvipe_capture::camera::DeviceError> {
            self.0.read(consume)
        }
        fn stop(&mut self) {
            self.0.stop();
        }
    }
    let buffers = vec![rgb_to_yuyv(&pattern(0), W, H)];
    let cam = Shrinks(FakeCamera::yuyv(W, H, buffers, vec![FakeStep::Lose]), 0);
    let mut source = CameraSource::open(cam, spec(), fast()).unwrap();
    let mut dst = vec![0u8; 3 * W * H];
    assert!(source.next_frame(&mut dst).unwrap_err().is_transient());
    let e = source.next_frame(&mut dst).unwrap_err();
    assert!(!e.is_transient(), "a changed size cannot go on: {e}");
    assert!(e.to_string().contains("came back"), "{e}");
}

/// A JPEG as a UVC camera sends it: no Huffman tables, an `AVI1` APP0 segment instead.
fn uvc_style(jpeg: &[u8]) -> Vec<u8> {
    let mut out = vec![0xFF, 0xD8];
    out.extend_from_slice(&[0xFF, 0xE0, 0x00, 0x10]);
    out.extend_from_slice(b"AVI1\0");
    out.extend_from_slice(&[0; 9]);
    let mut i = 2;
    while i + 4 <= jpeg.len() {
        let marker = jpeg[i + 1];
        if marker == 0xDA {
            out.extend_from_slice(&jpeg[i..]);
            break;
        }
        let len = usize::from(jpeg[i + 2]) << 8 | usize::from(jpeg[i + 3]);
        if marker != 0xC4 && marker != 0xE0 {
            out.extend_from_slice(&jpeg[i..i + 2 + len]);
        }
        i += 2 + len;
    }
    out
}

#[test]
fn mjpg_frames_decode_into_the_buffer_with_or_without_huffman_tables() {
    let rgb = pattern(1);
    let mut jpeg = Vec::new();
    jpeg_encoder::Encoder::new(&mut jpeg, 95)
        .encode(&rgb, W as u16, H as u16, jpeg_encoder::ColorType::Rgb)
        .unwrap();
    let stripped = uvc_style(&jpeg);
    assert!(
        stripped.len() < jpeg.len(),
        "the Huffman tables were removed"
    );
    let format = StreamFormat {
        width: W,
        height: H,
        stride: 0,
        format: CameraFormat::Mjpg,
        fps: 30.0,
    };
    let garbage = vec![0xFF, 0xD8, 0xFF, 0xC0, 0, 3, 1, 2];
    let cam = FakeCamera::new(format, vec![jpeg, stripped, garbage], vec![]);
    let mut source = CameraSource::open(cam, spec(), fast()).unwrap();
    let mut dst = vec![0u8; 3 * W * H];
    for k in 0..2 {
        source.next_frame(&mut dst).unwrap().unwrap();
        let mean = dst
            .iter()
            .zip(&rgb)
            .map(|(a, b)| (f64::from(*a) - f64::from(*b)).abs())
            .sum::<f64>()
            / dst.len() as f64;
        assert!(mean < 4.0, "frame {k}: mean error {mean}");
    }
    let e = source.next_frame(&mut dst).unwrap_err();
    assert!(matches!(e, CaptureError::BadBuffer { .. }), "{e}");
    // A JPEG of another size is refused, not written.
    let mut other = Vec::new();
    jpeg_encoder::Encoder::new(&mut other, 90)
        .encode(
            &pattern(0)[..3 * W * (H / 2)],
            W as u16,
            (H / 2) as u16,
            jpeg_encoder::ColorType::Rgb,
        )
        .unwrap();
    let cam = FakeCamera::new(format, vec![other], vec![]);
    let mut source = CameraSource::open(cam, spec(), fast()).unwrap();
    let e = source.next_frame(&mut dst).unwrap_err();
    assert!(e.to_string().contains("32×8"), "{e}");
}

#[test]
fn the_real_device_path_reports_a_missing_node_clearly() {
    let e = rvipe_capture::open("v4l2:/dev/video-does-not-exist:320x240@15").unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, CaptureError::Camera { .. }), "{text}");
    assert!(
        text.contains("/dev/video-does-not-exist") && text.contains("open"),
        "{text}"
    );
    assert!(matches!(
        rvipe_capture::open("v4l2:"),
        Err(CaptureError::BadSpec(_))
    ));
}
