//! `rvipe-bench ipc`: publish → receive latency of a 640×480 RGB frame through the
//! iceoryx2 transport and the in-process twin (one process, the consumer polling).

use anyhow::{Result, anyhow};
use rvipe_ipc::shm::{FrameServiceConfig, ShmFramePublisher, ShmFrameSubscriber};
use rvipe_ipc::{FrameHeader, FramePublisher, FrameSubscriber, Header, local, pixel_format};
use std::time::Instant;

fn measure(
    tx: &mut dyn FramePublisher,
    rx: &mut dyn FrameSubscriber,
    frames: usize,
    header: FrameHeader,
) -> Result<(f64, f64)> {
    let mut us = Vec::with_capacity(frames);
    for seq in 0..frames as u64 + 10 {
        let t = Instant::now();
        tx.publish(FrameHeader { seq, ..header }, &mut |px| px.fill(seq as u8))
            .map_err(|e| anyhow!("{e}"))?;
        let mut seen = false;
        while !seen {
            rx.newest(&mut |h, px| seen = h.seq == seq && px[px.len() - 1] == seq as u8)
                .map_err(|e| anyhow!("{e}"))?;
        }
        if seq >= 10 {
            us.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    us.sort_by(f64::total_cmp);
    Ok((
        us[us.len() / 2],
        us[(us.len() * 99 / 100).min(us.len() - 1)],
    ))
}

/// Both transports.
pub fn run(frames: usize) -> Result<serde_json::Value> {
    let (w, h) = (640u32, 480u32);
    let header = FrameHeader {
        width: w,
        height: h,
        stride: 3 * w,
        pixel_format: pixel_format::RGB8,
        ..Default::default()
    };
    let cfg = FrameServiceConfig {
        max_len: header.payload_len(),
        ..FrameServiceConfig::default()
    };
    let prefix = format!("rvipe-bench-{}", std::process::id());
    let mut rx = ShmFrameSubscriber::create(&prefix, cfg).map_err(|e| anyhow!("{e}"))?;
    let mut tx = ShmFramePublisher::create(&prefix, cfg).map_err(|e| anyhow!("{e}"))?;
    let (shm_p50, shm_p99) = measure(&mut tx, &mut rx, frames, header)?;
    let (mut ltx, mut lrx) = local::channel(header.payload_len(), 2);
    let (local_p50, local_p99) = measure(&mut ltx, &mut lrx, frames, header)?;
    println!(
        "ipc 640x480 RGB, publish (fill once) -> newest: iceoryx2 p50 {shm_p50:.1} us p99 {shm_p99:.1} us; in-process p50 {local_p50:.1} us p99 {local_p99:.1} us"
    );
    Ok(serde_json::json!({
        "bench": "ipc", "frame_bytes": header.payload_len(), "frames": frames,
        "shm_p50_us": shm_p50, "shm_p99_us": shm_p99, "local_p50_us": local_p50, "local_p99_us": local_p99,
        "includes": "loan (zero-fill) + one write of every pixel + send + receive + reading the last byte",
    }))
}
