//! `rvipe-bench ipc`: hand-off latency of RGB frames (640×480, 1280×720, 1920×1080) from
//! a producer thread to a consumer thread through iceoryx2 shared memory, and the same
//! bytes through a Unix domain socket, in one run. The clock starts when the producer
//! has written the pixels (into the loan, or into its socket buffer) and stops when the
//! consumer holds the whole frame; the consumer busy-polls the shared memory and blocks
//! in `read` on the socket.

use anyhow::{Result, anyhow};
use rvipe_ipc::clock::monotonic_ns;
use rvipe_ipc::shm::{FrameServiceConfig, ShmFramePublisher, ShmFrameSubscriber};
use rvipe_ipc::{FrameHeader, Header, SlicePublisher, SliceSubscriber, pixel_format};
use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::mpsc;
use std::time::Duration;

const WARM_UP: u64 = 10;

fn quantiles(mut us: Vec<f64>) -> (f64, f64, f64) {
    us.sort_by(f64::total_cmp);
    let at = |q: f64| us[((us.len() as f64 * q) as usize).min(us.len() - 1)];
    (at(0.5), at(0.99), us[us.len() - 1])
}

fn shm_handoff(header: FrameHeader, frames: u64, prefix: &str) -> Result<(f64, f64, f64)> {
    let cfg = FrameServiceConfig {
        max_len: header.payload_len(),
        ..FrameServiceConfig::default()
    };
    let (ready_tx, ready_rx) = mpsc::channel();
    let (ack_tx, ack_rx) = mpsc::channel::<()>();
    let p = prefix.to_string();
    let consumer = std::thread::spawn(move || -> Result<Vec<f64>> {
        let mut rx = ShmFrameSubscriber::create(&p, cfg).map_err(|e| anyhow!("{e}"))?;
        ready_tx.send(()).map_err(|e| anyhow!("{e}"))?;
        let mut us = Vec::new();
        let mut seen = 0;
        while seen < frames + WARM_UP {
            let mut got = None;
            rx.newest(&mut |h, px| {
                if px[px.len() - 1] == h.seq as u8 {
                    got = Some((h.seq, monotonic_ns().saturating_sub(h.capture_time_ns)));
                }
            })
            .map_err(|e| anyhow!("{e}"))?;
            if let Some((seq, ns)) = got {
                if seq >= WARM_UP {
                    us.push(ns as f64 * 1e-3);
                }
                seen += 1;
                ack_tx.send(()).map_err(|e| anyhow!("{e}"))?;
            }
        }
        Ok(us)
    });
    ready_rx.recv().map_err(|e| anyhow!("{e}"))?;
    let mut tx = ShmFramePublisher::create(prefix, cfg).map_err(|e| anyhow!("{e}"))?;
    std::thread::sleep(Duration::from_millis(50));
    let len = header.payload_len();
    for seq in 0..frames + WARM_UP {
        tx.publish_with(len, &mut |px| {
            px.fill(seq as u8);
            Some(FrameHeader {
                seq,
                capture_time_ns: monotonic_ns(),
                ..header
            })
        })
        .map_err(|e| anyhow!("{e}"))?;
        // One frame in flight: the next one after the consumer had this one.
        ack_rx
            .recv_timeout(Duration::from_secs(5))
            .map_err(|e| anyhow!("consumer: {e}"))?;
    }
    let us = consumer
        .join()
        .map_err(|_| anyhow!("consumer panicked"))??;
    Ok(quantiles(us))
}

fn socket_handoff(len: usize, frames: u64) -> Result<(f64, f64, f64)> {
    let (mut a, mut b) = UnixStream::pair()?;
    let (ack_tx, ack_rx) = mpsc::channel::<()>();
    let consumer = std::thread::spawn(move || -> Result<Vec<f64>> {
        let mut buf = vec![0u8; 8 + len];
        let mut us = Vec::new();
        for seq in 0..frames + WARM_UP {
            b.read_exact(&mut buf)?;
            let sent = u64::from_le_bytes(buf[..8].try_into()?);
            if seq >= WARM_UP {
                us.push(monotonic_ns().saturating_sub(sent) as f64 * 1e-3);
            }
            ack_tx.send(()).map_err(|e| anyhow!("{e}"))?;
        }
        Ok(us)
    });
    let mut frame = vec![0u8; 8 + len];
    for seq in 0..frames + WARM_UP {
        frame[8..].fill(seq as u8);
        frame[..8].copy_from_slice(&monotonic_ns().to_le_bytes());
        a.write_all(&frame)?;
        ack_rx
            .recv_timeout(Duration::from_secs(5))
            .map_err(|e| anyhow!("consumer: {e}"))?;
    }
    let us = consumer
        .join()
        .map_err(|_| anyhow!("consumer panicked"))??;
    Ok(quantiles(us))
}

/// Every size, both transports.
pub fn run(frames: usize) -> Result<serde_json::Value> {
    let mut rows = Vec::new();
    for (w, h) in [(640u32, 480u32), (1280, 720), (1920, 1080)] {
        let header = FrameHeader {
            width: w,
            height: h,
            stride: 3 * w,
            pixel_format: pixel_format::RGB8,
            ..Default::default()
        };
        let prefix = format!("rvipe-bench-{}-{w}", std::process::id());
        let (s50, s99, smax) = shm_handoff(header, frames as u64, &prefix)?;
        let (u50, u99, umax) = socket_handoff(header.payload_len(), frames as u64)?;
        println!(
            "ipc {w}x{h} RGB hand-off: iceoryx2 p50 {s50:.1} us p99 {s99:.1} us max {smax:.1} us | unix socket p50 {u50:.1} us p99 {u99:.1} us max {umax:.1} us | socket/iceoryx2 p50 {:.1}x p99 {:.1}x",
            u50 / s50,
            u99 / s99
        );
        rows.push(serde_json::json!({
            "width": w, "height": h, "bytes": header.payload_len(),
            "shm_p50_us": s50, "shm_p99_us": s99, "shm_max_us": smax,
            "socket_p50_us": u50, "socket_p99_us": u99, "socket_max_us": umax,
            "ratio_p50": u50 / s50, "ratio_p99": u99 / s99,
        }));
    }
    Ok(serde_json::json!({
        "bench": "ipc", "frames": frames, "sizes": rows,
        "measures": "producer thread -> consumer thread, from pixels written to frame held; iceoryx2 consumer busy-polls, socket consumer blocks in read",
    }))
}
