//! Helpers the daemon's process tests share.

#![allow(clippy::unwrap_used, dead_code)]

use rvipe_ipc::shm::ShmMessageSubscriber;
use rvipe_ipc::{MessageSubscriber, StatsMessage};
use std::process::Child;
use std::time::{Duration, Instant};

/// Waits for `child` to exit, killing it and failing after `seconds`.
pub fn wait_exit(child: &mut Child, seconds: u64) -> std::process::ExitStatus {
    let deadline = Instant::now() + Duration::from_secs(seconds);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("process did not exit within {seconds} s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Waits until every stage in `stages` has published its first stats message.
pub fn wait_for(prefix: &str, stages: &[&str]) {
    let mut rx = ShmMessageSubscriber::<StatsMessage>::create(prefix).unwrap();
    let mut seen: Vec<String> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    while !stages.iter().all(|s| seen.iter().any(|x| x == s)) {
        assert!(Instant::now() < deadline, "stages up: {seen:?}");
        rx.drain(&mut |m| seen.push(m.stage_name().to_string()))
            .unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
}
